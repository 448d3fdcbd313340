"""The project folder (SPEC "Project folder (input contract)") read and validated into a model.Project."""

from __future__ import annotations

import datetime as dt
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..config import COARSE_MODES
from ..errors import InputError
from ..model import ControlPoints, DesignSource, Project
from . import schedules
from .ifc import read_ifc_design
from .meshes import list_design, read_element_mesh
from .scans import is_ignored, list_epochs, scan_bounds, scan_listing
from .tables import read_control_points, read_precedence, read_project_toml, read_schedule

PROJECT_TOML = "project.toml"
DESIGN_DIR = "design"
SCANS_DIR = "scans"
SCHEDULE_CSV = "schedule.csv"
PRECEDENCE_CSV = "precedence.csv"
CONTROL_POINTS_CSV = "control_points.csv"
SCHEDULE_XER = "schedule.xer"
SCHEDULE_XML = "schedule.xml"
TASK_ELEMENTS_CSV = "task_elements.csv"


def load_project(root: Path, coarse: str | None = None) -> Project:
    """Read project.toml, design/ (meshes, or one IFC model), the plan (schedule.csv, else a task schedule:
    schedule.xer or schedule.xml tied to elements by task_elements.csv or [schedule] element_field, else the
    IFC's work schedule), precedence.csv (else the task links), control_points.csv; list scans/. What of the
    inputs cannot be used but does not stop the run is listed in Project.warnings, one line each.
    ``coarse`` overrides project.toml's registration.coarse (``evaluate`` compares the modes on one folder).

    Coordinates are metres relative to two local origins (design and scan frames), so that state-plane
    magnitudes never meet float32 downstream: design_origin is the floor of the design's minimum corner;
    scan_origin is the design origin (coarse = none, shared CRS; for an IFC model with a map conversion, the
    rounded CRS position of the design origin, the conversion becoming the coarse transform), the rounded mean of the scan-side
    control points (control-points), or the rounded centre of the first scan file's box (auto).
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "project folder not found")
    toml_path = root / PROJECT_TOML
    if not toml_path.is_file():
        raise InputError(toml_path, "file not found (every project needs a project.toml)")
    cfg = read_project_toml(toml_path)
    if coarse is not None:
        if coarse not in COARSE_MODES:
            raise InputError(
                "--coarse", f"unknown coarse registration '{coarse}'; choose one of {', '.join(COARSE_MODES)}"
            )
        cfg = cfg.replace(registration={"coarse": coarse})
    scale = cfg.unit_scale
    files: dict[str, Path] = {"project.toml": toml_path}

    warnings: list[str] = []
    meshes, ifc = _read_design(root / DESIGN_DIR, scale, cfg.registration.coarse)
    if ifc is not None:
        warnings += ifc.warnings
        files[f"{DESIGN_DIR}/{ifc.source.path.name}"] = ifc.source.path
        design_source = ifc.source
    else:
        for mesh in meshes:
            files[f"design/{mesh.name}"] = mesh.source
        design_source = DesignSource(kind="meshes", path=root / DESIGN_DIR)
    names = [m.name for m in meshes]
    design_origin = np.floor(np.min([m.vertices.min(axis=0) for m in meshes], axis=0)).astype(np.float64)
    elements = tuple(replace(m, vertices=m.vertices - design_origin) for m in meshes)

    schedule_path = root / SCHEDULE_CSV
    tasks = None
    if schedule_path.is_file():
        schedule = read_schedule(schedule_path, names)
        files["schedule"] = schedule_path
        unscheduled = [n for n in names if n not in set(schedule["element"])]
        if unscheduled:
            warnings.append(
                f"{schedule_path}: no rows for {', '.join(unscheduled)} (in {DESIGN_DIR}/): their planned POC stays empty"
            )
    else:
        tasks = _task_schedule(root, cfg, ifc, meshes, files, warnings)
        if tasks is None:
            raise InputError(
                schedule_path,
                "file not found (the plan is required: schedule.csv, schedule.xer, schedule.xml or an IFC work schedule)",
            )
        schedule = schedules.planned_schedule(tasks.tasks, _day_before_first_scan(root / SCANS_DIR))
        design_source = replace(design_source, schedule=tasks.kind)
        unplanned = sorted(set(names) - set(schedule["element"]))
        if unplanned:
            warnings.append(
                f"{tasks.source}: {len(unplanned)} element(s) no task produces have no planned POC: "
                + schedules._listing(unplanned)
            )

    precedence: tuple[tuple[str, str], ...] = ()
    precedence_path = root / PRECEDENCE_CSV
    if precedence_path.exists():
        precedence = read_precedence(precedence_path, names)
        files["precedence"] = precedence_path
    elif tasks is not None:
        precedence, loose = schedules.element_precedence(tasks)
        warnings += loose

    coarse = cfg.registration.coarse
    cp_path = root / CONTROL_POINTS_CSV
    control: ControlPoints | None = None
    if coarse == "control-points" and not cp_path.is_file():
        raise InputError(cp_path, 'file not found (required by registration.coarse = "control-points")')
    # With a shared CRS (none) control points are meaningless; with auto they are read if present.
    if coarse != "none" and cp_path.exists():
        control = read_control_points(cp_path, scale)
        files["control_points"] = cp_path

    listing = scan_listing(root / SCANS_DIR)
    epochs = listing.checked(root / SCANS_DIR)
    warnings += listing.warnings()
    if control is not None:
        _check_control_point_columns(control, meshes)

    crs_transform = None
    if coarse == "none" and design_source.conversion != "none":
        # the model's map conversion places it in the scans' CRS: scan origin near the placed design origin
        to_world = design_source.to_world
        scan_origin = np.round(to_world[:3, :3] @ design_origin + to_world[:3, 3])
        crs_transform = to_world.copy()
        crs_transform[:3, 3] = to_world[:3, :3] @ design_origin + to_world[:3, 3] - scan_origin
    elif coarse == "none":
        scan_origin = design_origin.copy()
    elif coarse == "control-points":
        scan_origin = np.round(control.scan.mean(axis=0))
    elif epochs:  # auto
        lo, hi = scan_bounds(epochs[0].files[0], scale)
        scan_origin = np.round((lo + hi) / 2.0)
    else:  # auto, no scan yet: the coarse step says so when it runs
        scan_origin = design_origin.copy()
    scan_origin = scan_origin.astype(np.float64)

    if control is not None:
        control = ControlPoints(control.design - design_origin, control.scan - scan_origin, control.source)

    return Project(
        root=root,
        config=cfg,
        elements=elements,
        schedule=schedule,
        precedence=precedence,
        control_points=control,
        epochs=epochs,
        design_origin=design_origin,
        scan_origin=scan_origin,
        files=files,
        tasks=() if tasks is None else tasks.tasks,
        design_source=design_source,
        crs_transform=crs_transform,
        warnings=tuple(warnings),
    )


def _day_before_first_scan(scans_dir: Path) -> dt.date | None:
    """So a scan dated before every task reads planned 0 (the scan folder's own errors come later, in order)."""
    try:
        epochs = list_epochs(scans_dir)
    except InputError:
        return None
    return epochs[0].date - dt.timedelta(days=1) if epochs else None


def _read_design(design_dir: Path, scale: float, coarse: str):
    """(element meshes in metres, not origin-subtracted; the IfcDesign or None): one IFC model, or meshes."""
    present = [p for p in sorted(design_dir.iterdir()) if not is_ignored(p)] if design_dir.is_dir() else []
    models = [p for p in present if p.suffix.lower() == ".ifc"]
    if not models:
        return [read_element_mesh(p, scale) for p in list_design(design_dir)], None
    if len(models) > 1:
        raise InputError(design_dir, f"holds {len(models)} IFC models ({', '.join(p.name for p in models)}); give one")
    others = [p.name for p in present if p not in models]
    if others:
        raise InputError(
            design_dir,
            f"holds an IFC model ({models[0].name}) and other files ({', '.join(others)}); give one or the other",
        )
    design = read_ifc_design(models[0], coarse)
    return list(design.elements), design


def _task_schedule(root: Path, cfg, ifc, meshes, files: dict, warnings: list[str]):
    """The task schedule the plan comes from when there is no schedule.csv: schedule.xer or schedule.xml (a file
    given beside the model wins over the model's own work schedule), else the IFC's work schedule; or None."""
    xer, xml = root / SCHEDULE_XER, root / SCHEDULE_XML
    if xer.is_file() and xml.is_file():
        raise InputError(root, f"holds both {SCHEDULE_XER} and {SCHEDULE_XML}; give one schedule")
    lookup = schedules.ElementLookup(
        frozenset(m.name for m in meshes), {m.global_id: m.name for m in meshes if m.global_id}
    )
    for path, reader in ((xer, schedules.read_xer), (xml, schedules.read_mspdi)):
        if not path.is_file():
            continue
        mapping_path = root / TASK_ELEMENTS_CSV
        mapping = None
        if mapping_path.is_file():
            mapping = schedules.read_task_elements(mapping_path, lookup)
            files["task_elements"] = mapping_path
        found = reader(path, lookup, mapping, cfg.schedule.element_field, mapping_path)
        files["schedule"] = path
        if ifc is not None and ifc.model.by_type("IfcTask"):
            warnings.append(f"{ifc.source.path}: its work schedule is not used ({path.name} is given)")
        warnings += found.warnings
        return found
    if ifc is None:
        return None
    found = schedules.read_ifc_schedule(ifc.model, ifc.source.path, ifc.element_of)
    if found is not None:
        warnings += found.warnings
    return found


def _check_control_point_columns(control: ControlPoints, meshes) -> None:
    """Scan and design columns swapped: the scan_* points lie on the design and the design_* points far from it
    (design and scan frames apart, as they are when control points are needed). Said before the scans are read,
    which would otherwise blame them ("none of its points lies within 3 m of the design")."""
    lo = np.min([m.vertices.min(axis=0) for m in meshes], axis=0)
    hi = np.max([m.vertices.max(axis=0) for m in meshes], axis=0)
    margin = max(10.0, float(np.linalg.norm(hi - lo)))  # metres: a pick is on the design, give or take its size

    def distance(points: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.maximum(np.maximum(lo - points, points - hi), 0.0), axis=1)

    design_side, scan_side = distance(control.design), distance(control.scan)
    if (design_side > margin).all() and (scan_side <= margin).all():
        raise InputError(
            control.source,
            f"the design_* and scan_* columns look swapped: the scan_* points lie on the design (within "
            f"{scan_side.max():.1f} m of its box) and the design_* points {design_side.min():.0f} m or more away from "
            "it; design_x,design_y,design_z are picked on the design, scan_x,scan_y,scan_z in the scans",
        )
