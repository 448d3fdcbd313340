"""Small data classes shared by the io, method and orchestration layers (numpy arrays inside, no I/O)."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .config import ProjectConfig


@dataclass(frozen=True)
class ElementMesh:
    """One design element: a triangle mesh in metres, relative to the project's design origin."""

    name: str
    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64
    source: Path | None = None


@dataclass(frozen=True)
class ControlPoints:
    """Picked point pairs for coarse registration, metres, each relative to its own frame's origin."""

    design: np.ndarray  # (N, 3) float64
    scan: np.ndarray  # (N, 3) float64
    source: Path | None = None


@dataclass(frozen=True)
class ScanEpoch:
    """All passes of one scan date, listed (not read): reading happens in the ingest step."""

    date: dt.date
    files: tuple[Path, ...]

    @property
    def key(self) -> str:
        return self.date.isoformat()


@dataclass(frozen=True)
class Project:
    """A project folder, read and validated (scans listed, not loaded)."""

    root: Path
    config: ProjectConfig
    elements: tuple[ElementMesh, ...]
    schedule: pd.DataFrame  # columns element, date (datetime.date), planned_poc (float)
    precedence: tuple[tuple[str, str], ...]  # (predecessor, successor)
    control_points: ControlPoints | None
    epochs: tuple[ScanEpoch, ...]
    design_origin: np.ndarray  # (3,) float64, project units*scale = metres, subtracted from design coordinates
    scan_origin: np.ndarray  # (3,) float64, metres, subtracted from scan coordinates
    files: dict[str, Path] = field(default_factory=dict)  # role -> path, for lineage
    warnings: tuple[str, ...] = ()  # one line each: accepted, but worth a look (printed by the CLI)

    @property
    def element_names(self) -> list[str]:
        return [e.name for e in self.elements]


@dataclass(frozen=True)
class VirtualCloud:
    """Design surfaces sampled into points; ``labels[i]`` indexes ``names``."""

    points: np.ndarray  # (N, 3) float64
    labels: np.ndarray  # (N,) int32
    names: tuple[str, ...]
    normals: np.ndarray | None = None  # (N, 3) float64, outward face normals where known
    # What depends on this cloud alone (its KD-tree, its surface cells) is built once and kept with the cloud,
    # so every date and step that meets the same cloud object reuses it, and it goes when the cloud goes.
    _derived: dict = field(default_factory=dict, compare=False, repr=False)

    def element(self, index: int) -> np.ndarray:
        return self.points[self.labels == index]

    def derived(self, key, build):
        """``build()`` once per cloud and ``key`` (hashable: names and configuration values)."""
        if key not in self._derived:
            self._derived[key] = build()
        return self._derived[key]


@dataclass(frozen=True)
class Segments:
    """Per-element fragments of one scan date, in the scan frame; ``labels[i]`` indexes the element names."""

    points: np.ndarray  # (M, 3) float64
    labels: np.ndarray  # (M,) int32
    names: tuple[str, ...] = ()  # the element names ``labels`` index (the virtual cloud's)

    def element(self, index: int) -> np.ndarray:
        return self.points[self.labels == index]


# Element status on a date (methods that can tell; ``report.status`` derives it for the others). In forms:
# formwork stands around it and nothing of its concrete shows (what is inside cannot be seen).
NOT_STARTED, IN_PROGRESS, COMPLETE, OCCLUDED, IN_FORMS = (
    "not-started",
    "in-progress",
    "complete",
    "occluded",
    "in-forms",
)
COMPLETE_AT = 95.0  # % read as complete: the report reads 96-99 % on a finished slab (section 5.2)


@dataclass(frozen=True)
class ElementResult:
    """One element's measurement on one scan date (before the rules across dates)."""

    element: str
    detected: bool
    poc_raw: float | None  # the day's own measurement, None when not detected
    built_area: float  # m², what the method measured as built (A in equation 4-1)
    design_area: float  # m², the design counterpart (A')
    fragment_points: int
    status: str = ""  # not-started | in-progress | complete | occluded | in-forms (methods that can tell)
    confidence: float | None = None
