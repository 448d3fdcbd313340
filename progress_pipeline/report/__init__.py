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
other callers: ``element_table``, ``draw_headline_pictures`` (the heat map, difference map and S-curve with
their inputs' digests, which ``write_project_pictures`` then copies rather than draws again),
``write_project_pictures``, ``write_date_report`` (one date, e.g. a Dagster partition) and ``write_index_page``,
Pure: no Dagster and no terminal output here (``orchestration.metadata`` and ``tools.progress`` hold those).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import ProjectConfig
from ..io._atomic import atomic_output
from ..io._links import clone
from ..io.tables import write_csv_atomic
from ..method.transforms import parse_matrix
from ..model import ElementMesh, Project, VirtualCloud
from . import clouds, html, plots, views
from .labels import label_asbuilt, label_counts
from .status import element_status

__all__ = [
    "DateClouds",
    "RenderCache",
    "ReportProject",
    "draw_headline_pictures",
    "element_table",
    "label_asbuilt",
    "label_counts",
    "write_date_clouds",
    "write_date_report",
    "write_index_page",
    "write_project_pictures",
    "write_reports",
]

REPORT_DIR = "report"
CLOUD_NAME = "asbuilt_labelled.laz"
DATE_CLOUD_THREADS = 3  # the labelled cloud, its plan and its oblique views, written side by side
REPORT_PAGE_THREADS = 2  # dates' pages drawn at once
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


def _headline(table: pd.DataFrame, weights: Mapping[str, float], schedule: pd.DataFrame | None, weights_by: str):
    """name -> (digest of its inputs, draw(path)) of the heat map, difference map and S-curve of ``table``."""
    label = "design surface area" if weights_by == "area" else "design volume"
    draws = {
        "heat_map": ((table,), lambda path: plots.heat_map_png(table, path)),
        "difference_map": ((table,), lambda path: plots.difference_map_png(table, path)),
        "s_curve": (
            (table, sorted(weights.items()), schedule, label),
            lambda path: plots.s_curve_png(table, weights, path, schedule=schedule, weights_label=label),
        ),
    }
    return {name: (RenderCache.digest((name, inputs)), draw) for name, (inputs, draw) in draws.items()}


def draw_headline_pictures(
    table: pd.DataFrame, elements, schedule: pd.DataFrame | None, out: Path, weights_by: str = "area"
) -> dict[str, Path]:
    """The heat map, difference map and S-curve of ``table`` (``element_table``) drawn into ``out``
    (``heat_map.png``, ...), each one's input digest recorded in ``out``'s render cache, so that a report drawn
    from the same table copies them (``write_project_pictures(..., drawn=out)``) instead of drawing them again."""
    out = Path(out)
    cache, files = RenderCache(out), {}
    weights = plots.element_weights(elements, by=weights_by)
    for name, (digest, draw) in _headline(table, weights, schedule, weights_by).items():
        files[name] = Path(draw(out / f"{name}.png"))
        cache.record(files[name], digest)
    cache.save()
    return files


def write_project_pictures(
    table: pd.DataFrame,
    project: ReportProject | Project,
    out: Path,
    weights_by: str = "area",
    drawn: Path | None = None,
) -> dict[str, Path]:
    """The project-wide pictures and tables (``table`` from ``element_table``) into ``out``. ``drawn``: a folder
    of ``draw_headline_pictures`` (the poc_table roll-up's, for the UI): a picture it holds from the same inputs
    is copied from there, byte for byte what drawing it gives, not drawn a second time."""
    out = Path(out)
    files = {}
    weights = plots.element_weights(project.elements, by=weights_by)
    previous = RenderCache(drawn) if drawn is not None else None
    for name, (digest, draw) in _headline(table, weights, project.schedule, weights_by).items():
        path = out / f"{name}.png"
        source = previous.holds(f"{name}.png", digest) if previous is not None else None
        if source is not None:
            files[name] = _copy(source, path)
        else:
            files[name] = Path(draw(path))
    files["schedule_variance_png"] = plots.schedule_variance_png(table, out / "schedule_variance.png")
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


@dataclass(frozen=True)
class DateClouds:
    """A date's cloud products (``write_date_clouds``): files relative to the report folder, the pictures'
    captions, the download links and notes its page shows."""

    files: dict[str, str]  # key -> path relative to the report folder
    images: dict[str, str]  # caption -> path relative to the report folder, in page order
    downloads: dict[str, str]  # link text -> href relative to the report folder
    notes: tuple[str, ...] = ()


def write_date_clouds(
    out: Path,
    date: str,
    points: np.ndarray,
    virtual: VirtualCloud,
    transform: np.ndarray,
    match: float,
    scan_origin: np.ndarray,
    unit_scale: float,
) -> DateClouds:
    """The heavy part of a date's report, which depends only on that date: its as-built cloud (scan frame)
    labelled by element with the distance to design, as LAZ for CloudCompare/Potree, and pictured in plan and
    oblique views by element and by distance. Written into ``out/<date>/``."""
    date = str(date)[:10]
    folder = Path(out) / date
    points = np.asarray(points, dtype=np.float64)
    names = list(virtual.names)
    labels, distance = label_asbuilt(points, virtual, transform, match)
    # The LAZ file and the two views are independent: written side by side (the LAZ encoder, the z-buffer sorts
    # and PNG compression release the GIL). Each view is rasterised once for both its colourings.
    captions = {
        ("plan", "element"): "Plan view (north up) of the as-built points, coloured by element",
        ("oblique", "element"): "Oblique view of the as-built points, coloured by element",
        ("plan", "distance"): "Plan view coloured by distance to the design (0-10 cm; grey beyond 0.5 m)",
        ("oblique", "distance"): "Oblique view coloured by distance to the design",
    }  # in page order
    with ThreadPoolExecutor(max_workers=DATE_CLOUD_THREADS) as pool:
        las = pool.submit(
            clouds.write_labelled_las,
            folder / CLOUD_NAME,
            points,
            scan_origin,
            labels,
            names,
            distance,
            scale=unit_scale,
            date=date,
        )
        drawn = {
            kind: pool.submit(
                view,
                points,
                labels,
                names,
                {c: folder / f"{kind}_by_{c}.png" for c in ("element", "distance")},
                distance,
            )
            for kind, view in (("plan", views.plan_views), ("oblique", views.oblique_views))
        }
        cloud = las.result()
        pictures = {kind: future.result() for kind, future in drawn.items()}
    images = {caption: pictures[kind][color_by] for (kind, color_by), caption in captions.items()}
    sidecar = cloud.with_name(f"{cloud.stem}.classes.json")
    files = {"cloud": cloud, "cloud_classes": sidecar} | {f"image:{path.stem}": path for path in images.values()}
    downloads = {
        "labelled as-built cloud (LAZ; classification 64 + element, extra dims element_id, distance_to_design)": cloud,
        "class \u2192 element table (JSON)": sidecar,
    }
    note = (
        "Points are labelled with the element of the nearest registered design point within "
        f"{match * 100:.0f} cm; {int((labels < 0).sum()):,} of {len(labels):,} points are on no element. "
        "Points on faces shared by two elements (a deck top under a parapet) take either label. "
        "Distance to design = distance to the nearest sampled design point (measured up to 1 m)."
    )

    def rel(path: Path) -> str:
        return Path(path).relative_to(out).as_posix()

    return DateClouds(
        {k: rel(v) for k, v in files.items()},
        {k: rel(v) for k, v in images.items()},
        {k: rel(v) for k, v in downloads.items()},
        (note,),
    )


def write_date_report(
    out: Path,
    project: ReportProject | Project,
    table: pd.DataFrame,
    registration_row: Mapping,
    date: str,
    clouds_of_date: DateClouds | None = None,
    nav: tuple[tuple[str, str], ...] = (("project index", "index.html"),),
    transform: np.ndarray | None = None,
    cache: RenderCache | None = None,
    project_pictures: Mapping[str, Path] | None = None,
) -> dict[str, Path]:
    """One date's page into ``out`` (``out/<date>.html`` and ``out/<date>/``): its element table with status
    and plan, registration, the POC pictures up to that date, the design meshes coloured by status, and the
    date's cloud products when given (``write_date_clouds``, already in ``out``).

    ``table``: ``element_table`` of all dates (the heat map shows the dates up to this one). ``transform``:
    the date's ``Registration.transform``; by default parsed from ``registration_row`` (9 significant digits).
    ``cache``: pictures, and the page itself, whose inputs did not change since they were drawn are not drawn
    again. ``project_pictures``: ``write_project_pictures``'s files of the same ``table``; on the last date the
    pictures so far show the whole table, so its ``heat_map`` and ``difference_map`` are copied, byte for byte
    what drawing them again gives."""
    out = Path(out)
    date = str(date)[:10]
    folder = out / date
    cache = cache if cache is not None else RenderCache(out)
    day = table[table["scan_date"] == date]
    so_far = table[table["scan_date"] <= date]
    files: dict[str, Path] = {}
    images: dict[str, Path] = {}
    downloads: dict[str, str] = {}
    transform = np.asarray(transform, dtype=np.float64) if transform is not None else transform_of(registration_row)
    if clouds_of_date is not None:
        images.update({caption: out / rel for caption, rel in clouds_of_date.images.items()})
        downloads.update(clouds_of_date.downloads)
        files.update({key: out / rel for key, rel in clouds_of_date.files.items()})
    images["Plan vs as-built POC on this date (bar colour = status, black tick = plan)"] = cache.draw(
        folder / "plan_vs_actual.png", (day, date), lambda p: plots.plan_vs_actual_png(table, date, p)
    )
    whole = (project_pictures or {}) if len(so_far) == len(table) else {}  # the last date: so far = everything

    def so_far_picture(name: str, draw) -> Path:
        source = whole.get(name)
        return cache.draw(
            folder / f"{name}_so_far.png",
            (so_far,),
            (lambda p: _copy(source, p)) if source is not None else (lambda p: draw(so_far, p)),
        )

    images["As-built POC up to this date"] = so_far_picture("heat_map", plots.heat_map_png)
    if so_far["planned_poc"].notna().any():
        images["As-built \u2212 planned up to this date"] = so_far_picture("difference_map", plots.difference_map_png)
    files.update({f"image:{path.stem}": path for path in images.values()})

    status = dict(zip(day["element"], day["status"]))
    origin = project.scan_origin if transform is not None else project.design_origin
    files["meshes"] = cache.draw(
        folder / MESH_NAME,
        (sorted(status.items()), transform, origin, [(e.name, e.vertices, e.faces) for e in project.elements]),
        lambda p: clouds.write_status_meshes(
            p, project.elements, status, origin, transform=transform, scale=project.config.unit_scale, date=date
        ),
    )
    downloads["design meshes coloured by status (PLY, scan frame)"] = f"{date}/{MESH_NAME}"
    downloads["status of each mesh (JSON)"] = f"{date}/{Path(MESH_NAME).stem}.elements.json"
    notes = clouds_of_date.notes if clouds_of_date is not None else ()
    row = dict(registration_row)
    # The page embeds its pictures: it is drawn again when one of their bytes, a value it shows, a link (a date
    # added after it) or the code that writes pages changed, and kept otherwise.
    page_inputs = (
        html.code_digest(),
        date,
        sorted(row.items()),
        day,
        [(caption, hashlib.sha256(Path(path).read_bytes()).hexdigest()) for caption, path in images.items()],
        project.config.name,
        list(nav),
        sorted(downloads.items()),
        list(notes),
    )
    files["report"] = cache.draw(
        out / f"{date}.html",
        page_inputs,
        lambda p: html.write_scan_report(
            p, date, row, day, images, project.config.name, nav=nav, downloads=downloads, notes=notes
        ),
    )
    return files


def _copy(source: Path, path: Path) -> Path:
    clone(source, path)  # atomic, by reflink where the file system allows
    return path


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
    date_clouds: Mapping[str, DateClouds] | None = None,
    drawn: Path | None = None,
) -> dict[str, Path]:
    """Every picture, table, report and cloud of a ``ProjectResult`` into ``directory/report/``.

    ``project``: a ``ReportProject`` (or a ``model.Project``). ``date_clouds``: date -> the date's cloud
    products already written into ``directory/report/`` (``write_date_clouds``); or ``scans`` (date -> that
    date's as-built points in the scan frame) with ``virtual`` (the virtual cloud) and ``transforms`` (date ->
    the date's exact composite transform) to write them here. Pictures whose inputs did not change since the
    last call on the same folder are kept (a new date redraws only its own). Returns name -> path of every
    file (``index``, ``heat_map``, ..., ``report:<date>``, ``cloud:<date>``, ``meshes:<date>``, ...).
    ``on_date(date)`` is called as each date's page starts (a progress bar). ``drawn``: a folder of
    ``draw_headline_pictures`` to copy the pictures of the same table from (``write_project_pictures``)."""
    out = Path(directory) / REPORT_DIR
    out.mkdir(parents=True, exist_ok=True)
    cache = RenderCache(out)
    table = element_table(result.poc, project.schedule)
    files = write_project_pictures(table, project, out, weights_by=weights_by, drawn=drawn)
    pictures = dict(files)  # the pages read these while this thread adds the pages' files to ``files``
    registration = result.registration
    rows = {str(r["scan_date"])[:10]: r.to_dict() for _, r in registration.iterrows()}
    transforms = dict(transforms or {})
    date_clouds = dict(date_clouds or {})
    dates = sorted(table["scan_date"].unique())
    reports = {}

    def page(i: int, date: str) -> dict[str, Path]:
        nav = [("project index", "index.html")]
        if i > 0:
            nav.append((f"\u2190 previous scan ({dates[i - 1]})", f"{dates[i - 1]}.html"))
        if i + 1 < len(dates):
            nav.append((f"next scan ({dates[i + 1]}) \u2192", f"{dates[i + 1]}.html"))
        clouds_of_date = date_clouds.get(date)
        if (
            clouds_of_date is None
            and scans is not None
            and virtual is not None
            and date in scans
            and date in transforms
        ):
            clouds_of_date = write_date_clouds(
                out, date, scans[date], virtual, transforms[date], project.config.thresholds.match,
                project.scan_origin, project.config.unit_scale,
            )  # fmt: skip
        return write_date_report(
            out, project, table, rows.get(date, {"scan_date": date}), date, clouds_of_date, tuple(nav),
            transform=transforms.get(date), cache=cache, project_pictures=pictures,
        )  # fmt: skip

    # The dates' pages are independent (each its own pictures, meshes and HTML): drawn side by side.
    with ThreadPoolExecutor(max_workers=REPORT_PAGE_THREADS) as pool:
        pages = []
        for i, date in enumerate(dates):
            if on_date:
                on_date(date)
            pages.append((date, pool.submit(page, i, date)))
        for date, future in pages:
            for key, path in future.result().items():
                files[f"{key}:{date}"] = path
            reports[date] = f"{date}.html"

    files["index"] = write_index_page(out, project, table, registration, files, reports, weights_by=weights_by)
    cache.save()
    return files


class RenderCache:
    """Which inputs each drawn file of a report folder was drawn from (a digest per file, kept in the folder's
    ``.render-cache.json``): a file whose inputs are unchanged and whose bytes are still there is not drawn
    again. Inputs are tables, arrays and plain values; the digest covers their contents exactly."""

    NAME = ".render-cache.json"

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        try:
            self._digests = json.loads((self.folder / self.NAME).read_text())
        except (FileNotFoundError, ValueError):
            self._digests = {}

    @staticmethod
    def digest(inputs) -> str:
        h = hashlib.sha256()

        def feed(value):
            if isinstance(value, pd.DataFrame):
                h.update(repr(list(value.columns)).encode())
                h.update(pd.util.hash_pandas_object(value, index=False).to_numpy().tobytes())
            elif isinstance(value, np.ndarray):
                h.update(repr((value.dtype.str, value.shape)).encode())
                h.update(np.ascontiguousarray(value).tobytes())
            elif isinstance(value, (list, tuple)):
                h.update(b"(")
                for v in value:
                    feed(v)
                h.update(b")")
            else:
                h.update(repr(value).encode())

        feed(inputs)
        return h.hexdigest()

    def draw(self, path: Path, inputs, draw) -> Path:
        """``path``, drawn by ``draw(path)`` unless it exists and was drawn from the same ``inputs``."""
        path = Path(path)
        key = path.relative_to(self.folder).as_posix()
        digest = self.digest(inputs)
        if self._digests.get(key) == digest and path.is_file():
            return path
        drawn = Path(draw(path))
        self._digests[key] = digest
        return drawn

    def record(self, path: Path, digest: str) -> None:
        """``path`` (in the folder) was just drawn from inputs of ``digest``."""
        self._digests[Path(path).relative_to(self.folder).as_posix()] = digest

    def holds(self, key: str, digest: str) -> Path | None:
        """The folder's file ``key`` when it is there and was drawn from inputs of ``digest``; else None."""
        path = self.folder / key
        return path if self._digests.get(key) == digest and path.is_file() else None

    def save(self) -> None:
        with atomic_output(self.folder / self.NAME) as f:
            f.write(json.dumps(self._digests, indent=0, sort_keys=True).encode())
