"""The method's stages in the order of the report's Figure 4.1, each a function of exactly what it needs:

    1    virtual_cloud        design meshes -> labelled points on their surfaces
    2    coarse_registration  design -> scan frame: control points (Horn), identity (shared CRS) or found (auto)
         ingest               one date's passes, merged, metres, cropped to the design's surroundings
    3-4  register             match + fine registration of the date (the method's own)
    5    segment              per-element fragments of the date
    6    measure              the date's own POC per element (``raw_rows``: its table)
    7-8  roll_up              the rules across dates, then the plan and the differences

The Dagster assets (``orchestration/assets.py``, one asset per stage) are the only composition: ``run``,
``demo``, ``evaluate`` and ``bench`` all materialize them. Steps 3-6 are the method's (``method.build_method``:
``coverage`` by default, ``spr811`` the report's); the rest is shared.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .config import ProjectConfig
from .errors import InputError
from .io.crs import ScanCRS, check_crs_units, unit_family
from .io.scans import RawPoints, read_epoch, read_epoch_within
from .method import Method, auto_registration, planning, resting, rules, sampling, visibility
from .method import coarse as coarse_step
from .method import units as units_check
from .method.arrays import column_max, column_min
from .method.coarse import CoarseRegistration
from .method.registration import Registration, crop_box
from .method.transforms import apply, rotation_angle_deg
from .model import ControlPoints, ElementMesh, ElementResult, ScanEpoch, Segments, VirtualCloud


def virtual_cloud(elements: Sequence[ElementMesh], config: ProjectConfig) -> VirtualCloud:
    """Step 1: every element's design surfaces sampled at the configured spacing."""
    return sampling.virtual_cloud(elements, config.sampling.spacing)


def coarse_registration(
    config: ProjectConfig,
    control_points: ControlPoints | None,
    epochs: Sequence[ScanEpoch],
    scan_origin: np.ndarray,
    virtual: VirtualCloud,
    scans_dir: Path | str,
    crs_transform: np.ndarray | None = None,
) -> CoarseRegistration:
    """Step 2: design -> scan frame from control points, identity when both share a CRS (``crs_transform``, the
    design's own georeference, when it has one: an IFC map conversion), or found from the project's scans pooled
    over its dates (auto)."""
    mode = config.registration.coarse
    if mode == "none":
        return coarse_step.identity(crs_transform)
    if mode == "control-points":
        check_control_point_units(control_points, config)
        return coarse_step.absolute_orientation(control_points.design, control_points.scan)
    if not epochs:
        raise InputError(scans_dir, 'registration.coarse = "auto" needs at least one scan date to find the design in')
    cfg = config.auto_registration
    found = auto_registration.auto_register(
        virtual.points, virtual.normals, pooled_scans(epochs, config, scan_origin), where=str(scans_dir), cfg=cfg
    )
    return CoarseRegistration(found.transform, np.zeros(0), {**found.figures(), "dates": len(epochs)})


def check_control_point_units(control_points: ControlPoints, config: ProjectConfig) -> None:
    """Design and scan sides of the control points in different units (a rigid transform keeps their spread;
    3.28x or 0.3048x means feet on one side, metres on the other): one line naming control_points.csv."""
    ratio = units_check.control_point_scale(control_points.design, control_points.scan)
    mixed = units_check.mixed_units(ratio, config.units_check.control_scale_tolerance)
    if mixed is None:
        return
    scans, design = ("feet", "metres") if mixed == "scans-ft" else ("metres", "feet")
    raise InputError(
        control_points.source or "control_points.csv",
        f"the scan points spread {ratio:.3f} times the design points (a rigid fit keeps 1): the scans look like "
        f'{scans} and the design like {design}; project.toml\'s one units = "{config.units}" cannot read both',
    )


def pooled_scans(
    epochs: Sequence[ScanEpoch], config: ProjectConfig, scan_origin: np.ndarray
) -> list[auto_registration.ScanDate]:
    """Every scan date, uncropped, thinned for the automatic coarse registration, with the sensor's drive
    recovered from the full-density scan (it orients the surface normals). One date is read at a time."""
    cfg = config.auto_registration
    dates = []
    for epoch in epochs:
        points = read_epoch(epoch, config.unit_scale, scan_origin)
        stride = max(1, len(points) // cfg.trajectory_points)  # every k-th point keeps the density pattern
        stations = visibility.estimate_trajectory(points[::stride], config.scanner.sensor_height)
        thinned = points[sampling.voxel_downsample(points, cfg.refine_voxel)]
        del points
        dates.append(auto_registration.ScanDate(thinned, stations))
    return dates


@dataclass(frozen=True)
class AsBuiltCloud:
    """One date's scan: passes merged, metres relative to the scan origin, cropped to the design's surroundings."""

    date: str
    points: np.ndarray  # (N, 3) float64
    points_read: int  # before cropping (the report's "points in original as-built point cloud")
    sources: dict = field(default_factory=dict)  # the scan files read: lake path -> sha256 (lineage)
    raw: RawPoints | None = None  # the same points as the LAS files' integers (how the lake keeps them)
    units: dict = field(default_factory=dict)  # the files' CRS (io.crs.ScanCRS fields) and the scan noise figures


def scan_box(virtual: VirtualCloud, coarse: CoarseRegistration) -> tuple[np.ndarray, np.ndarray]:
    """The box of the coarse-aligned virtual cloud (scan frame), which ``ingest`` crops around: computed once
    per project, so a date's ingest needs neither the cloud nor its transform."""
    moved = apply(coarse.transform, virtual.points)
    return column_min(moved), column_max(moved)


def ingest(
    epoch: ScanEpoch, config: ProjectConfig, scan_origin: np.ndarray, box: tuple[np.ndarray, np.ndarray]
) -> AsBuiltCloud:
    """Read the date's passes, keeping only points within the crop margin of the coarse-aligned design's box
    (``scan_box``; cropped while decoding: the full-size float64 scan never exists). The files' CRS must agree with
    ``units`` (checked from the headers before any point is read); without one, the scan's noise must not say
    the other unit (``check_scan_units``)."""
    crs, notes = check_crs_units(epoch.files, config.units)
    margin = config.registration.crop_margin
    low, high = crop_box(np.asarray(box, dtype=np.float64), margin)
    cropped, points_read, raw = read_epoch_within(epoch, config.unit_scale, scan_origin, low, high)
    if len(cropped) == 0:
        names = ", ".join(f.name for f in epoch.files)
        raise InputError(names, f"none of its {points_read} points lies within {margin} m of the design")
    figures = check_scan_units(epoch.key, cropped, config, decided=unit_family(crs.horizontal_unit) is not None)
    return AsBuiltCloud(epoch.key, cropped, points_read, raw=raw, units={**crs.to_dict(), **figures, "notes": notes})


UNIT_WORDS = {"m": "metres", "ft": "feet", "us-ft": "US survey feet"}


def check_scan_units(date: str, points: np.ndarray, config: ProjectConfig, decided: bool = False) -> dict:
    """The scan's planar-fit noise (``method.units``) in the project's units; when no CRS ``decided`` the units and
    the noise is one no scanner has in them but plausible in the other unit, the date fails with one line."""
    cfg = config.units_check
    evidence = units_check.noise_evidence(
        points, config.units, cfg.model_copy(update={"evidence": False}) if decided else cfg
    )
    if evidence.likely is not None:
        raise InputError(
            date,
            f"the scans' planar-fit noise is {evidence.noise * 1000:.2g} mm read in {UNIT_WORDS[config.units]} and "
            f"{evidence.noise_as_likely * 1000:.2g} mm read in {UNIT_WORDS[evidence.likely]} (a lidar's is "
            f"{cfg.noise_min * 1000:.2g}-{cfg.noise_max * 1000:.3g} mm): the data look like {UNIT_WORDS[evidence.likely]}, "
            f'project.toml says units = "{config.units}" (if they are, set [units_check] evidence = false)',
        )
    return evidence.figures


def register(method: Method, virtual: VirtualCloud, scan: AsBuiltCloud, coarse: CoarseRegistration) -> Registration:
    """Steps 3-4: match and fine-register one date's scan (fails the date loudly when untrustworthy)."""
    return method.register(virtual, scan.points, coarse, where=f"scan date {scan.date}")


def segment(method: Method, virtual: VirtualCloud, registration: Registration, scan: AsBuiltCloud) -> Segments:
    """Step 5: per-element fragments of the date."""
    return method.segment(virtual, registration, scan.points)


def measure(
    method: Method,
    virtual: VirtualCloud,
    registration: Registration,
    segments: Segments,
    scan: AsBuiltCloud,
    elements: Sequence[ElementMesh],
) -> pd.DataFrame:
    """Step 6: the day's own POC per element, as the date's raw table (``raw_rows``)."""
    meshes = [(e.vertices, e.faces) for e in elements]
    return raw_rows(scan.date, method.measure(virtual, registration, segments, scan.points, meshes))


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


def registration_row(scan: AsBuiltCloud, registration: Registration, coarse: CoarseRegistration) -> dict:
    """The date's row of registration.csv (report Table 5.3, and more)."""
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
        **registration.figures,  # the gate's evidence (method/local_search.py), gate_* columns
        **crs_columns(scan.units),  # (trailing)
    }


def crs_columns(units: dict) -> dict:
    """registration.csv's trailing CRS columns: what the scan files declare (empty where nothing) and the scan's
    planar-fit noise in the project's units."""
    crs = ScanCRS(**{k: units.get(k) for k in ScanCRS.__dataclass_fields__})
    return {
        "crs": crs.describe() if crs.source else "",
        "crs_source": crs.source or "",
        "crs_unit": crs.horizontal_unit or "",
        "crs_vertical_unit": crs.vertical_unit or "",
        "scan_noise_m": units.get("scan_noise_m", np.nan),
    }


POC_COLUMNS = ["element", "scan_date", "poc", "poc_raw", "planned_poc", "difference", "detected"]


def roll_up(
    raw: pd.DataFrame,
    element_names: Sequence[str],
    precedence: Sequence[tuple[str, str]],
    schedule: pd.DataFrame,
    config: ProjectConfig,
    elements: Sequence[ElementMesh] = (),
) -> pd.DataFrame:
    """Steps 7-8: the rules across dates, then planned POC and differences (contract columns first). With the
    design ``elements`` the precedence pairs along the load path (``resting.resting_pairs``) get rule (f)."""
    supports = resting.resting_pairs(elements, precedence, gap=config.coverage.bearing_gap) if elements else []
    t = config.thresholds
    final = rules.apply_rules(
        raw, element_names, precedence, t.successor_complete, t.predecessor_started, supports=supports
    )
    compared = planning.compare_with_plan(final, schedule)
    return compared[POC_COLUMNS + [c for c in compared.columns if c not in POC_COLUMNS]]


@dataclass(frozen=True)
class ProjectResult:
    """What ``run`` prints and exports: the roll-ups (read back from the lake)."""

    poc: pd.DataFrame  # element, scan_date, poc, poc_raw, planned_poc, difference, detected, ...
    registration: pd.DataFrame  # scan_date, points_in, points_matched, rmse_m, ...
    refused: dict[str, str] = field(default_factory=dict)  # scan date -> why it was not measured (keep_going)
