"""Self-contained HTML pages: one report per scan date and a project index linking them.

Every page is a single file that opens from a USB stick, an e-mail attachment or a SharePoint folder: images
are embedded as base64 ``data:`` URIs, the CSS is inline, there is no script, no web font and no reference
to any external URL. Links between pages (and to the exported clouds) are relative file names.

The pages are Jinja2 templates (``templates/``, autoescaped); this module turns the tables into the plain
values they show (formatted numbers, colours, links) and writes the result atomically.
"""

from __future__ import annotations

import base64
import datetime as dt
import functools
import hashlib
from collections.abc import Mapping, Sequence
from pathlib import Path

import jinja2
import numpy as np
import pandas as pd
from matplotlib.colors import to_hex

from ..io._atomic import atomic_output
from ..method.transforms import parse_matrix
from ..model import COMPLETE, IN_PROGRESS
from .plots import BAND_COLOURS, CLOSE_ENOUGH, POC_CMAP, UNACCEPTABLE, date_labels, difference_band
from .status import STATUS_COLOURS, STATUS_LABELS


@functools.cache
def _templates() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.PackageLoader("progress_pipeline.report", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=False,
    )


@functools.cache
def code_digest() -> str:
    """sha256 of the code that shapes a page besides its values: this module, the colours and labels it takes
    from ``plots`` and ``status``, and the templates (a page the render cache kept is drawn again when any
    changed)."""
    here = Path(__file__).parent
    h = hashlib.sha256()
    for path in [here / "html.py", here / "plots.py", here / "status.py", *sorted((here / "templates").iterdir())]:
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


def _render(template: str, path: Path, **values) -> Path:
    text = _templates().get_template(template).render(**values)
    path = Path(path)
    with atomic_output(path) as f:
        f.write(text.encode("utf-8"))
    return path


def data_uri(image: Path | bytes | str) -> str:
    """A PNG (file path or bytes) as a base64 data URI."""
    data = image if isinstance(image, bytes) else Path(image).read_bytes()
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _num(v, fmt: str = "{:.0f}", missing: str = "\u2013") -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)) or (not isinstance(v, str) and pd.isna(v)):
        return missing
    return fmt.format(v)


def _signed(v) -> str:
    """A difference in points: signed, but a plain 0 (and a dash when unknown)."""
    return _num(v, "{:+.0f}") if pd.notna(v) and round(float(v)) != 0 else _num(v)


def _status(status: str) -> dict:
    return {
        "label": STATUS_LABELS.get(status, status),
        "colour": STATUS_COLOURS.get(status, "#424242"),
        "dark": status == IN_PROGRESS,
    }


def _figures(images: Mapping[str, Path | bytes]) -> list[tuple[str, str]]:
    return [(caption, data_uri(image)) for caption, image in images.items()]


def element_rows(table: pd.DataFrame) -> dict:
    """The element table of a date (element, status, POC, the day's measurement, plan, difference, variance)
    as the values the page shows."""
    has_variance = "variance_days" in table.columns
    head = ["element", "status", "as-built POC (%)", "measured today (%)", "planned POC (%)", "difference (points)"]
    head += ["schedule variance (days)"] if has_variance else []
    head += ["detected"]
    rows = []
    for _, r in table.iterrows():
        diff = r.get("difference", np.nan)
        band = difference_band(float(diff) if pd.notna(diff) else np.nan)
        variance = r.get("variance_days") if has_variance else np.nan
        note = r.get("note", "") if "note" in table.columns else ""
        rows.append(
            {
                "element": r["element"],
                "status": _status(str(r.get("status", ""))),
                "poc": _num(r.get("poc")),
                "poc_raw": _num(r.get("poc_raw")),
                "planned": _num(r.get("planned_poc")),
                "difference": _signed(diff),
                "band_colour": BAND_COLOURS[band],
                "band_dark": band == "unacceptable",
                "variance": _signed(variance),
                "variance_note": note if has_variance and not pd.notna(variance) and note else "",
                "detected": "yes" if bool(r.get("detected")) else "no",
            }
        )
    return {"head": head, "rows": rows, "variance": has_variance}


def registration_items(row: Mapping) -> tuple[list[tuple[str, str]], list[list[str]]]:
    """A date's registration figures as (label, value) pairs, and its composite transform's rows."""
    items = [
        ("points read (all passes)", _num(row.get("points_in"), "{:,.0f}")),
        ("points near the design (after cropping)", _num(row.get("points_near_design"), "{:,.0f}")),
        ("matched pairs (design \u2194 scan, within threshold)", _num(row.get("points_matched"), "{:,.0f}")),
        ("fine-registration RMSE", _num(row.get("rmse_m"), "{:.3f} m")),
        (
            "ICP iterations / converged",
            f"{_num(row.get('icp_iterations'))} / {'yes' if row.get('icp_converged') else 'no'}",
        ),
        ("fine correction: translation", _num(row.get("fine_translation_m"), "{:.3f} m")),
        ("fine correction: rotation", _num(row.get("fine_rotation_deg"), "{:.3f}\u00b0")),
        ("control-point RMSE (coarse)", _num(row.get("control_rmse_m"), "{:.3f} m")),
    ]
    try:
        matrix = [[f"{v: .6f}" for v in r] for r in parse_matrix(row.get("transform", ""))]
    except (ValueError, TypeError):
        matrix = []
    return items, matrix


BANDS = (
    (f"|d| \u2264 {CLOSE_ENOUGH:g} close enough", BAND_COLOURS["close"], False),
    (f"{CLOSE_ENOUGH:g} < |d| \u2264 {UNACCEPTABLE:g} check", BAND_COLOURS["check"], False),
    (f"|d| > {UNACCEPTABLE:g} unacceptable", BAND_COLOURS["unacceptable"], True),
)


def write_scan_report(
    path: Path,
    date: str,
    registration_row: Mapping,
    element_table: pd.DataFrame,
    images: Mapping[str, Path | bytes],
    project_name: str,
    nav: Sequence[tuple[str, str]] = (("project index", "index.html"),),
    downloads: Mapping[str, str] | None = None,
    summary: Mapping[str, str] | None = None,
    notes: Sequence[str] = (),
) -> Path:
    """One scan date as one self-contained HTML file.

    ``images``: caption -> PNG (path or bytes), shown in that order after the tables. ``nav``: (text,
    relative href) links at the top. ``downloads``: text -> relative file name (exported clouds, meshes).
    ``summary``: tile label -> value shown at the top; by default computed from the tables."""
    day = dt.date.fromisoformat(str(date)[:10])
    if summary is None:
        n = len(element_table)
        complete = int((element_table.get("status", pd.Series(dtype=str)) == COMPLETE).sum())
        diff = element_table["difference"] if "difference" in element_table else pd.Series(dtype=float)
        summary = {
            "elements complete": f"{complete} / {n}",
            f"cells beyond \u00b1{UNACCEPTABLE:g} points": str(int((diff.abs() > UNACCEPTABLE).sum())),
            "registration RMSE": _num(registration_row.get("rmse_m"), "{:.3f} m"),
            "matched pairs": _num(registration_row.get("points_matched"), "{:,.0f}"),
        }
    items, matrix = registration_items(registration_row)
    return _render(
        "scan.html.j2",
        path,
        title=f"{project_name} \u2013 scan {day.isoformat()}",
        header=f"{project_name}: scan of {day:%B} {day.day}, {day.year}",
        subtitle="Progress report from the lidar scan against the 4D design model",
        nav=list(nav),
        summary=list(summary.items()),
        elements=element_rows(element_table),
        bands=BANDS,
        registration=items,
        matrix=matrix,
        images=_figures(images),
        downloads=list((downloads or {}).items()),
        notes=list(notes),
    )


def summary_cells(table: pd.DataFrame, links: Mapping[str, str] | None = None) -> dict:
    """Element x date POC values (as in Table 5.5) coloured as the heat map; date headers link to the reports."""
    links = links or {}

    def cell(v) -> tuple[str, str, str]:
        if v is None or pd.isna(v):
            return _num(v), "", ""
        rgba = POC_CMAP(float(np.clip(v, 0, 100)) / 100.0)
        ink = "black" if 0.299 * rgba[0] + 0.587 * rgba[1] + 0.114 * rgba[2] > 0.55 else "white"
        return _num(v), to_hex(rgba), ink

    dates = [(label, links.get(c, "")) for c, label in zip(table.columns, date_labels(table.columns))]
    return {"dates": dates, "rows": [(name, [cell(v) for v in row]) for name, row in table.iterrows()]}


def write_index(
    path: Path,
    project_name: str,
    reports: Mapping[str, str],
    summary: pd.DataFrame,
    images: Mapping[str, Path | bytes] | None = None,
    registration: pd.DataFrame | None = None,
    downloads: Mapping[str, str] | None = None,
    tiles: Mapping[str, str] | None = None,
) -> Path:
    """The project page: links to every date's report (``reports``: date -> relative file name), the element x
    date POC table ``summary`` (``plots.element_by_date(poc, "poc")``), the pictures, the registration table."""
    dates = sorted(reports)
    links = []
    for d in dates:
        day = dt.date.fromisoformat(str(d)[:10])
        links.append((f"{day:%A, %B} {day.day}, {day.year}", reports[d]))
    rows = []
    for _, r in (registration if registration is not None else pd.DataFrame()).iterrows():
        d = str(r["scan_date"])[:10]
        rows.append(
            {
                "date": d,
                "href": reports.get(d, ""),
                "points_in": _num(r.get("points_in"), "{:,.0f}"),
                "points_matched": _num(r.get("points_matched"), "{:,.0f}"),
                "rmse": _num(r.get("rmse_m"), "{:.3f}"),
                "iterations": _num(r.get("icp_iterations")),
            }
        )
    span = f"{len(dates)} scan dates" + (f", {dates[0]} to {dates[-1]}" if dates else "")
    return _render(
        "index.html.j2",
        path,
        title=f"{project_name} \u2013 progress",
        header=f"{project_name}: construction progress",
        subtitle=span,
        nav=[],
        tiles=list((tiles or {}).items()),
        dates=links,
        summary=summary_cells(summary, reports),
        images=_figures(images or {}),
        registration=rows,
        downloads=list((downloads or {}).items()),
    )
