"""Figures of a fixed pixel size written as PNG, without pyplot (no global state, safe in threads)."""

from __future__ import annotations

import io
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..io._atomic import atomic_output

DPI = 100


def figure(width_px: int, height_px: int) -> Figure:
    fig = Figure(figsize=(width_px / DPI, height_px / DPI), dpi=DPI, facecolor="white")
    FigureCanvasAgg(fig)
    return fig


def png_bytes(fig: Figure) -> bytes:
    """The figure at exactly its pixel size (no tight bbox), without the version-dependent Software tag."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def write_png(fig: Figure, path: Path) -> Path:
    path = Path(path)
    data = png_bytes(fig)
    with atomic_output(path) as f:
        f.write(data)
    return path
