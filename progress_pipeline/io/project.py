"""The project folder (SPEC "Project folder (input contract)") read and validated into a model.Project."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..config import COARSE_MODES
from ..errors import InputError
from ..model import ControlPoints, ElementMesh, Project
from .meshes import list_design, read_element_mesh
from .scans import scan_bounds, scan_listing
from .tables import read_control_points, read_precedence, read_project_toml, read_schedule

PROJECT_TOML = "project.toml"
DESIGN_DIR = "design"
SCANS_DIR = "scans"
SCHEDULE_CSV = "schedule.csv"
PRECEDENCE_CSV = "precedence.csv"
CONTROL_POINTS_CSV = "control_points.csv"


def load_project(root: Path, coarse: str | None = None) -> Project:
    """Read project.toml, design/, schedule.csv, precedence.csv, control_points.csv; list scans/.
    ``coarse`` overrides project.toml's registration.coarse (``evaluate`` compares the modes on one folder).

    Coordinates are metres relative to two local origins (design and scan frames), so that state-plane
    magnitudes never meet float32 downstream: design_origin is the floor of the design's minimum corner;
    scan_origin is the design origin (coarse = none, shared CRS), the rounded mean of the scan-side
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

    meshes = [read_element_mesh(p, scale) for p in list_design(root / DESIGN_DIR)]
    for mesh in meshes:
        files[f"design/{mesh.name}"] = mesh.source
    names = [m.name for m in meshes]
    design_origin = np.floor(np.min([m.vertices.min(axis=0) for m in meshes], axis=0)).astype(np.float64)
    elements = tuple(ElementMesh(m.name, m.vertices - design_origin, m.faces, m.source) for m in meshes)

    schedule_path = root / SCHEDULE_CSV
    if not schedule_path.is_file():
        raise InputError(schedule_path, "file not found (the schedule is required: element,date,planned_poc)")
    schedule = read_schedule(schedule_path, names)
    files["schedule"] = schedule_path

    precedence: tuple[tuple[str, str], ...] = ()
    precedence_path = root / PRECEDENCE_CSV
    if precedence_path.exists():
        precedence = read_precedence(precedence_path, names)
        files["precedence"] = precedence_path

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
    warnings = listing.warnings()
    unscheduled = [n for n in names if n not in set(schedule["element"])]
    if unscheduled:
        warnings.append(
            f"{schedule_path}: no rows for {', '.join(unscheduled)} (in {DESIGN_DIR}/): their planned POC stays empty"
        )
    if control is not None:
        _check_control_point_columns(control, meshes)

    if coarse == "none":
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
        warnings=tuple(warnings),
    )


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
