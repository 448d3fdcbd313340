"""The method end to end for one project, in the order of the report's Figure 4.1:

    virtual cloud -> coarse registration -> per scan date: ingest, register (match + ICP), segment, measure
    -> rules across dates -> comparison with the plan.

Each stage is a function here so the Dagster assets (one per stage) and the CLI compose the same code.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import numpy as np
import pandas as pd

from .config import DEFAULT_METHOD, ProjectConfig
from .errors import InputError
from .io.project import SCANS_DIR
from .io.scans import read_epoch, read_epoch_within
from .method import auto_registration, coverage, planning, rules, sampling, spr811, visibility
from .method import coarse as coarse_step
from .method.registration import Registration, crop_box
from .method.transforms import apply, rotation_angle_deg
from .model import ElementResult, Project, ScanEpoch, Segments, VirtualCloud

METHODS: dict[str, ModuleType] = {coverage.NAME: coverage, spr811.NAME: spr811}


def method_module(name: str | None, config: ProjectConfig) -> ModuleType:
    name = name or config.method or DEFAULT_METHOD
    if name not in METHODS:
        raise InputError("--method", f"unknown method '{name}'; choose one of {', '.join(METHODS)}")
    return METHODS[name]


@dataclass(frozen=True)
class EpochResult:
    date: str
    registration: Registration
    segments: Segments
    elements: list[ElementResult]


@dataclass(frozen=True)
class ProjectResult:
    poc: pd.DataFrame  # element, scan_date, poc, poc_raw, planned_poc, difference, detected, ...
    registration: pd.DataFrame  # scan_date, points_in, points_matched, rmse_m, ...
    epochs: list[EpochResult]


def build_virtual_cloud(project: Project) -> VirtualCloud:
    """Step 1: every element's design surfaces sampled at the configured spacing."""
    return sampling.virtual_cloud(project.elements, project.config.sampling.spacing)


def coarse_registration(project: Project, virtual: VirtualCloud | None = None) -> coarse_step.CoarseRegistration:
    """Step 2: design -> scan frame from control points, identity when both share a CRS (an IFC model's map
    conversion when it has one), or found from the
    project's scans pooled over its dates (auto; ``virtual`` is built when not given)."""
    mode = project.config.registration.coarse
    if mode == "none":
        return coarse_step.identity(project.crs_transform)
    if mode == "control-points":
        cp = project.control_points
        return coarse_step.absolute_orientation(cp.design, cp.scan)
    if mode == "auto":
        scans_dir = project.root / SCANS_DIR
        if not project.epochs:
            raise InputError(
                scans_dir, 'registration.coarse = "auto" needs at least one scan date to find the design in'
            )
        virtual = virtual if virtual is not None else build_virtual_cloud(project)
        found = auto_registration.auto_register(virtual.points, virtual.normals, pooled_scans(project), where=scans_dir)
        figures = {**found.figures(), "dates": len(project.epochs)}
        return coarse_step.CoarseRegistration(found.transform, np.zeros(0), figures)
    raise InputError(project.root / "project.toml", f"registration.coarse = '{mode}' is not available in this version")


def pooled_scans(project: Project) -> list[auto_registration.ScanDate]:
    """Every scan date, uncropped, thinned for the automatic coarse registration, with the sensor's drive
    recovered from the full-density scan (it orients the surface normals). One date is read at a time."""
    dates = []
    for epoch in project.epochs:
        points = read_epoch(epoch, project.config.unit_scale, project.scan_origin)
        stride = max(1, len(points) // TRAJECTORY_POINTS)  # every k-th point keeps the density pattern
        stations = visibility.estimate_trajectory(points[::stride], visibility.ScannerModel().sensor_height)
        thinned = points[sampling.voxel_downsample(points, auto_registration.REFINE_VOXEL)]
        del points
        dates.append(auto_registration.ScanDate(thinned, stations))
    return dates


TRAJECTORY_POINTS = 1_000_000  # the drive is recovered from at most this many points of a date


@dataclass(frozen=True)
class AsBuiltCloud:
    """One date's scan: passes merged, metres relative to the scan origin, cropped to the design's surroundings."""

    date: str
    points: np.ndarray  # (N, 3) float64
    points_read: int  # before cropping (the report's "points in original as-built point cloud")


def ingest(
    project: Project, epoch: ScanEpoch, virtual: VirtualCloud, coarse: coarse_step.CoarseRegistration
) -> AsBuiltCloud:
    """Read the date's passes, keeping only points within the crop margin of the coarse-aligned design's box
    (cropped while decoding: the full-size float64 scan never exists)."""
    low, high = crop_box(apply(coarse.transform, virtual.points), project.config.registration.crop_margin)
    cropped, points_read = read_epoch_within(epoch, project.config.unit_scale, project.scan_origin, low, high)
    if len(cropped) == 0:
        names = ", ".join(f.name for f in epoch.files)
        raise InputError(
            names,
            f"none of its {points_read} points lies within {project.config.registration.crop_margin} m of the design",
        )
    return AsBuiltCloud(epoch.key, cropped, points_read)


def design_meshes(project: Project) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(e.vertices, e.faces) for e in project.elements]


def register_epoch(
    method: ModuleType, virtual: VirtualCloud, scan: np.ndarray, coarse, config: ProjectConfig, date: str
) -> Registration:
    """Steps 3-4: match and fine-register one date's scan (fails the date loudly when untrustworthy)."""
    return method.register(virtual, scan, coarse, config, where=f"scan date {date}")


def segment_epoch(
    method: ModuleType, virtual: VirtualCloud, registration: Registration, config: ProjectConfig, scan: np.ndarray
) -> Segments:
    """Step 5: per-element fragments of the date."""
    return method.segment(virtual, registration, config, scan=scan)


def measure_epoch(
    method: ModuleType,
    virtual: VirtualCloud,
    registration: Registration,
    segments: Segments,
    config: ProjectConfig,
    scan: np.ndarray,
    meshes: list[tuple[np.ndarray, np.ndarray]],
) -> list[ElementResult]:
    """Step 6: the day's own POC per element."""
    return method.measure(virtual, registration, segments, config, scan=scan, meshes=meshes)


def process_epoch(
    method: ModuleType,
    virtual: VirtualCloud,
    scan: np.ndarray,
    coarse,
    config: ProjectConfig,
    date: str,
    meshes: list[tuple[np.ndarray, np.ndarray]],
) -> EpochResult:
    """Steps 3-6 for one scan date."""
    registration = register_epoch(method, virtual, scan, coarse, config, date)
    segments = segment_epoch(method, virtual, registration, config, scan)
    elements = measure_epoch(method, virtual, registration, segments, config, scan, meshes)
    return EpochResult(date, registration, segments, elements)


def raw_rows(date: str, elements: list[ElementResult]) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "element": [e.element for e in elements],
            "scan_date": date,
            "poc_raw": [np.nan if e.poc_raw is None else e.poc_raw for e in elements],
            "detected": [e.detected for e in elements],
            "status": [e.status for e in elements],
            "confidence": [np.nan if e.confidence is None else e.confidence for e in elements],
            "built_area_m2": [e.built_area for e in elements],
            "design_area_m2": [e.design_area for e in elements],
            "fragment_points": [e.fragment_points for e in elements],
        }
    )


def registration_row(scan: AsBuiltCloud, registration: Registration, coarse: coarse_step.CoarseRegistration) -> dict:
    fine = registration.fine
    return {
        "scan_date": scan.date,
        "points_in": scan.points_read,
        "points_matched": registration.points_matched,
        "points_near_design": registration.points_in,
        "rmse_m": registration.rmse,
        "icp_iterations": registration.iterations,
        "icp_converged": registration.converged,
        "fine_translation_m": float(np.linalg.norm(fine[:3, 3])),
        "fine_rotation_deg": rotation_angle_deg(fine),
        "control_rmse_m": coarse.rmse if len(coarse.residuals) else np.nan,
        "transform": " ".join(f"{v:.9g}" for v in registration.transform.ravel()),
    }


def roll_up(raw: pd.DataFrame, project: Project) -> pd.DataFrame:
    """Steps 7-8: the rules across dates, then planned POC and differences."""
    final = rules.apply_rules(
        raw, project.element_names, project.precedence, project.config.thresholds.successor_complete
    )
    compared = planning.compare_with_plan(final, project.schedule)
    first = ["element", "scan_date", "poc", "poc_raw", "planned_poc", "difference", "detected"]
    return compared[first + [c for c in compared.columns if c not in first]]


def run_project(project: Project, method: str | None = None, on_date=None) -> ProjectResult:
    """The whole method for every scan date of the project; ``on_date(date)`` is called as each date starts."""
    chosen = method_module(method, project.config)
    virtual = build_virtual_cloud(project)  # step 1
    coarse = coarse_registration(project, virtual)  # step 2
    meshes = design_meshes(project)
    epochs, raw, registrations = [], [], []
    for epoch in project.epochs:
        if on_date:
            on_date(epoch.key)
        scan = ingest(project, epoch, virtual, coarse)
        result = process_epoch(chosen, virtual, scan.points, coarse, project.config, epoch.key, meshes)  # steps 3-6
        epochs.append(result)
        raw.append(raw_rows(epoch.key, result.elements))
        registrations.append(registration_row(scan, result.registration, coarse))
    poc = roll_up(pd.concat(raw, ignore_index=True), project)  # steps 7-8
    return ProjectResult(poc=poc, registration=pd.DataFrame(registrations), epochs=epochs)
