"""What ops staff see: pictures, per-scan HTML reports, coloured clouds and meshes (issue 7).

``write_reports(result, project, directory, virtual, scans)`` writes everything into ``directory/report/``:

    index.html                     project page: links to every date, POC table, pictures, registration
    heat_map.png                   elements x dates coloured by as-built POC (report Table 5.5)
    difference_map.png             as-built - planned in the +-5 / +-10 bands (Table 5.6)
    s_curve.png, s_curve.csv       overall planned vs as-built % over time (weights: design surface area)
    schedule_variance.png, .csv    days ahead (+) / behind (-) the plan per element and date
    elements.csv                   the POC table with status and schedule variance
    <date>.html                    one self-contained report per scan date
    <date>/                        that date's pictures (PNG) and, when the clouds are given,
        asbuilt_labelled.laz       the registered as-built cloud, classification = 64 + element index
        asbuilt_labelled.classes.json
        design_status.ply          the design meshes coloured by status, in the scan frame
        design_status.elements.json

Everything is deterministic and offline; matplotlib draws with the Agg canvas, without pyplot. Pieces for
other callers: ``element_table``, ``write_project_pictures``, ``write_date_report`` (one date, e.g. a
Dagster partition) and ``write_index_page``,
Pure: no Dagster and no terminal output here (``orchestration.metadata`` and ``tools.progress`` hold those).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import ProjectConfig
from ..io.tables import write_csv_atomic
from ..method.transforms import parse_matrix
from ..model import ElementMesh, Project, VirtualCloud
from . import clouds, html, plots, views
from .labels import label_asbuilt, label_counts
from .status import element_status

__all__ = [
    "ReportProject",
    "element_table",
    "label_asbuilt",
    "label_counts",
    "write_date_report",
    "write_index_page",
    "write_project_pictures",
    "write_reports",
]

REPORT_DIR = "report"
CLOUD_NAME = "asbuilt_labelled.laz"
MESH_NAME = "design_status.ply"


def element_table(poc: pd.DataFrame, schedule: pd.DataFrame | None) -> pd.DataFrame:
    """The POC table with ``status`` (the method's, or derived) and ``variance_days`` / ``note`` (schedule)."""
    out = poc.copy()
    out["scan_date"] = out["scan_date"].map(lambda d: str(d)[:10])
    out["status"] = element_status(out)
    if schedule is not None and len(schedule):
        variance = plots.schedule_variance(out, schedule)[["element", "scan_date", "variance_days", "note"]]
    else:
        variance = out[["element", "scan_date"]].assign(variance_days=np.nan, note="no schedule")
    out = out.drop(columns=[c for c in ("variance_days", "note") if c in out.columns]).merge(
        variance, on=["element", "scan_date"], how="left"
    )
    return out


def transform_of(registration_row: Mapping) -> np.ndarray | None:
    """The composite 4x4 design -> scan transform from a registration row (its ``transform`` string)."""
    value = registration_row.get("transform")
    if value is None or (not isinstance(value, str) and pd.isna(value)):
        return None
    try:
        return parse_matrix(value)
    except ValueError:
        return None


@dataclass(frozen=True)
class ReportProject:
    """What the report needs of a project (a ``model.Project`` has the same attributes)."""

    config: ProjectConfig
    elements: tuple[ElementMesh, ...]
    schedule: pd.DataFrame
    design_origin: np.ndarray
    scan_origin: np.ndarray


def write_project_pictures(
    table: pd.DataFrame, project: ReportProject | Project, out: Path, weights_by: str = "area"
) -> dict[str, Path]:
    """The project-wide pictures and tables (``table`` from ``element_table``) into ``out``."""
    out = Path(out)
    weights = plots.element_weights(project.elements, by=weights_by)
    files = {
        "heat_map": plots.heat_map_png(table, out / "heat_map.png"),
        "difference_map": plots.difference_map_png(table, out / "difference_map.png"),
        "s_curve": plots.s_curve_png(
            table,
            weights,
            out / "s_curve.png",
            schedule=project.schedule,
            weights_label="design surface area" if weights_by == "area" else "design volume",
        ),
        "schedule_variance_png": plots.schedule_variance_png(table, out / "schedule_variance.png"),
    }
    s_curve = plots.s_curve_table(table, weights)
    write_csv_atomic(s_curve, out / "s_curve.csv")
    files["s_curve_csv"] = out / "s_curve.csv"
    write_csv_atomic(
        table[["element", "scan_date", "variance_days", "poc", "planned_poc", "note"]], out / "schedule_variance.csv"
    )
    files["schedule_variance_csv"] = out / "schedule_variance.csv"
    detected = table.assign(detected=table["detected"].map({True: "true", False: "false"}))
    write_csv_atomic(detected, out / "elements.csv")
    files["elements_csv"] = out / "elements.csv"
    return files


def write_date_report(
    out: Path,
    project: ReportProject | Project,
    table: pd.DataFrame,
    registration_row: Mapping,
    date: str,
    virtual: VirtualCloud | None = None,
    scan_points: np.ndarray | None = None,
    segments=None,
    nav: tuple[tuple[str, str], ...] = (("project index", "index.html"),),
    transform: np.ndarray | None = None,
) -> dict[str, Path]:
    """One date's pictures, clouds and HTML report into ``out`` (``out/<date>.html`` and ``out/<date>/``).

    ``table``: ``element_table`` of all dates (the heat map shows the dates up to this one). With
    ``virtual`` and ``scan_points`` (the date's cropped scan, scan frame) the as-built cloud is labelled,
    pictured and exported; without them, the pictures show ``segments`` (the method's top-face fragments)
    when given. The status meshes are always written (they need only the design and the transform).
    ``transform``: the date's ``Registration.transform``; by default parsed from ``registration_row`` (9
    significant digits, enough for pictures, but labels of points on faces two elements share may differ)."""
    out = Path(out)
    date = str(date)[:10]
    folder = out / date
    names = [e.name for e in project.elements]
    day = table[table["scan_date"] == date]
    so_far = table[table["scan_date"] <= date]
    files: dict[str, Path] = {}
    images: dict[str, Path] = {}
    transform = np.asarray(transform, dtype=np.float64) if transform is not None else transform_of(registration_row)
    downloads = {}

    points = labels = distance = None
    if virtual is not None and scan_points is not None and transform is not None:
        points = np.asarray(scan_points, dtype=np.float64)
        labels, distance = label_asbuilt(points, virtual, transform, project.config.thresholds.match)
        files["cloud"] = clouds.write_labelled_las(
            folder / CLOUD_NAME,
            points,
            project.scan_origin,
            labels,
            list(virtual.names),
            distance,
            scale=project.config.unit_scale,
            date=date,
        )
        downloads[
            "labelled as-built cloud (LAZ; classification 64 + element, extra dims element_id, distance_to_design)"
        ] = f"{date}/{CLOUD_NAME}"
        downloads["class \u2192 element table (JSON)"] = f"{date}/{Path(CLOUD_NAME).stem}.classes.json"
        names = list(virtual.names)
    elif segments is not None and len(segments.points):
        points, labels = segments.points, segments.labels
    if points is not None:
        kind = "as-built points" if distance is not None else "detected top-face fragments"
        images[f"Plan view (north up) of the {kind}, coloured by element"] = views.plan_view_png(
            points, labels, names, folder / "plan_by_element.png"
        )
        images[f"Oblique view of the {kind}, coloured by element"] = views.oblique_view_png(
            points, labels, names, folder / "oblique_by_element.png"
        )
        if distance is not None:
            images["Plan view coloured by distance to the design (0-10 cm; grey beyond 0.5 m)"] = views.plan_view_png(
                points, labels, names, folder / "plan_by_distance.png", distance=distance, color_by="distance"
            )
            images["Oblique view coloured by distance to the design"] = views.oblique_view_png(
                points, labels, names, folder / "oblique_by_distance.png", distance=distance, color_by="distance"
            )
    images["Plan vs as-built POC on this date (bar colour = status, black tick = plan)"] = plots.plan_vs_actual_png(
        table, date, folder / "plan_vs_actual.png"
    )
    images["As-built POC up to this date"] = plots.heat_map_png(so_far, folder / "heat_map_so_far.png")
    if so_far["planned_poc"].notna().any():
        images["As-built \u2212 planned up to this date"] = plots.difference_map_png(
            so_far, folder / "difference_map_so_far.png"
        )
    for _caption, path in images.items():
        files[f"image:{path.stem}"] = path

    status = dict(zip(day["element"], day["status"]))
    files["meshes"] = clouds.write_status_meshes(
        folder / MESH_NAME,
        project.elements,
        status,
        project.scan_origin if transform is not None else project.design_origin,
        transform=transform,
        scale=project.config.unit_scale,
        date=date,
    )
    downloads["design meshes coloured by status (PLY, scan frame)"] = f"{date}/{MESH_NAME}"
    downloads["status of each mesh (JSON)"] = f"{date}/{Path(MESH_NAME).stem}.elements.json"

    notes = []
    if labels is not None and distance is not None:
        notes.append(
            "Points are labelled with the element of the nearest registered design point within "
            f"{project.config.thresholds.match * 100:.0f} cm; {int((labels < 0).sum()):,} of {len(labels):,} points are on no element. "
            "Points on faces shared by two elements (a deck top under a parapet) take either label. "
            "Distance to design = distance to the nearest sampled design point."
        )
    files["report"] = html.write_scan_report(
        out / f"{date}.html",
        date,
        dict(registration_row),
        day,
        images,
        project.config.name,
        nav=nav,
        downloads=downloads,
        notes=notes,
    )
    return files


def write_index_page(
    out: Path,
    project: ReportProject | Project,
    table: pd.DataFrame,
    registration: pd.DataFrame,
    pictures: Mapping[str, Path],
    reports: Mapping[str, str] | None = None,
    weights_by: str = "area",
) -> Path:
    """``out/index.html``: headline tiles, links to the date reports (``reports``: date -> relative file name;
    default ``<date>.html`` for every date of ``table``), the POC table, the project pictures
    (``pictures``: as returned by ``write_project_pictures``) and the registration table."""
    out = Path(out)
    dates = sorted(table["scan_date"].unique())
    reports = dict(reports) if reports is not None else {d: f"{d}.html" for d in dates}
    weights = plots.element_weights(project.elements, by=weights_by)
    last = plots.s_curve_table(table, weights).iloc[-1]
    latest = table[table["scan_date"] == dates[-1]]
    tiles = {
        f"as-built on {dates[-1]}": f"{last['actual_pct']:.0f} %",
        "planned for that date": f"{last['planned_pct']:.0f} %",
        "elements complete": f"{int((latest['status'] == 'complete').sum())} / {len(latest)}",
        "cells beyond \u00b110 points": str(int((table["difference"].abs() > plots.UNACCEPTABLE).sum())),
    }
    images = {
        "As-built POC per element and scan date (cf. report Table 5.5)": pictures["heat_map"],
        "As-built \u2212 planned POC, bands \u00b15 / \u00b110 points (cf. Table 5.6)": pictures["difference_map"],
        f"Overall progress, elements weighted by design {'surface area' if weights_by == 'area' else 'volume'}": pictures[
            "s_curve"
        ],
        "Schedule variance: days ahead (+) or behind (\u2212) the plan": pictures["schedule_variance_png"],
    }
    downloads = {
        "POC table with status and schedule variance (CSV)": "elements.csv",
        "S-curve (CSV)": "s_curve.csv",
        "schedule variance (CSV)": "schedule_variance.csv",
    }
    return html.write_index(
        out / "index.html",
        project.config.name,
        reports,
        plots.element_by_date(table, "poc"),
        images=images,
        registration=registration,
        downloads=downloads,
        tiles=tiles,
    )


def write_reports(
    result,
    project: ReportProject | Project,
    directory: Path,
    virtual: VirtualCloud | None = None,
    scans: Mapping[str, np.ndarray] | None = None,
    weights_by: str = "area",
    on_date=None,
    transforms: Mapping[str, np.ndarray] | None = None,
) -> dict[str, Path]:
    """Every picture, table, report and cloud of a ``ProjectResult`` into ``directory/report/``.

    ``project``: a ``ReportProject`` (or a ``model.Project``). ``scans``: date -> that date's as-built points in
    the scan frame (``AsBuiltCloud.points``); with ``virtual`` (the virtual cloud) the per-date labelled LAS
    clouds and the distance pictures are written too. ``transforms``: date -> the date's exact composite
    transform (else parsed from the registration table's 9-digit ``transform``). Returns name -> path of every file
    (``index``, ``heat_map``, ..., ``report:<date>``, ``cloud:<date>``, ``meshes:<date>``, ...).
    ``on_date(date)`` is called as each date's page starts (a progress bar)."""
    out = Path(directory) / REPORT_DIR
    out.mkdir(parents=True, exist_ok=True)
    table = element_table(result.poc, project.schedule)
    files = write_project_pictures(table, project, out, weights_by=weights_by)
    registration = result.registration
    rows = {str(r["scan_date"])[:10]: r.to_dict() for _, r in registration.iterrows()}
    dates = sorted(table["scan_date"].unique())
    reports = {}
    for i, date in enumerate(dates):
        if on_date:
            on_date(date)
        nav = [("project index", "index.html")]
        if i > 0:
            nav.append((f"\u2190 previous scan ({dates[i - 1]})", f"{dates[i - 1]}.html"))
        if i + 1 < len(dates):
            nav.append((f"next scan ({dates[i + 1]}) \u2192", f"{dates[i + 1]}.html"))
        scan_points = scans[date] if (scans is not None and virtual is not None and date in scans) else None
        date_files = write_date_report(
            out,
            project,
            table,
            rows.get(date, {"scan_date": date}),
            date,
            virtual=virtual,
            scan_points=scan_points,
            nav=tuple(nav),
            transform=(transforms or {}).get(date),
        )
        for key, path in date_files.items():
            files[f"{key}:{date}"] = path
        reports[date] = f"{date}.html"

    files["index"] = write_index_page(out, project, table, registration, files, reports, weights_by=weights_by)
    return files
