"""Typed configuration of a project: what project.toml holds, every tuning value of the methods included.

One pydantic model per section, validated strictly (a TOML ``true`` is not a number, NaN is not a distance,
unknown keys are errors) and frozen. Defaults are the report's values, or for the default method's tuning the
values measured on the development scenes (``docs/accuracy.md``). The whole object is what lineage records
as a materialization's parameters, so a result always names the thresholds it was computed with.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

UNIT_TO_METRES = {"m": 1.0, "ft": 0.3048, "us-ft": 1200.0 / 3937.0}
COARSE_MODES = ("control-points", "none", "auto")
METHODS = ("coverage", "spr811")  # coverage: the default surface-coverage method; spr811: the report's
DEFAULT_METHOD = "coverage"
NAME_PATTERN = r"^[a-z0-9]([a-z0-9-]*[a-z0-9])?$"

Units = Literal["m", "ft", "us-ft"]
CoarseMode = Literal["control-points", "none", "auto"]
MethodName = Literal["coverage", "spr811"]


class Section(BaseModel):
    """A table of project.toml: strict types, no unknown keys, immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


def _m(default: float, description: str, gt: float | None = 0.0, ge: float | None = None, le: float | None = None):
    """A distance in metres (or another positive real) with its bounds."""
    return Field(default, gt=None if ge is not None else gt, ge=ge, le=le, description=description)


class RegistrationConfig(Section):
    coarse: CoarseMode = Field("control-points", description="control-points | none (shared CRS) | auto")
    icp_tolerance: float = _m(1e-6, "ICP stops when an iteration changes the transform by less (m and degrees)", le=1.0)
    icp_max_iterations: int = Field(200, gt=0, le=100_000, description="ICP iterations at most")
    crop_margin: float = _m(
        3.0, "scan points farther than this (m) from the design's box are dropped first", ge=0.0, le=100.0
    )


class Thresholds(Section):
    """Distances in metres, percentages in percent. Defaults are the report's."""

    match: float = _m(0.07, "NN matching / segmentation distance (report 4.1.2.1)", le=0.5)
    cluster: float = _m(1.5, "Euclidean clustering of top slices (appendix, pcsegdist)", le=20.0)
    top_slice: float = _m(0.07, "thickness of the top slice below an element's highest point", le=1.0)
    successor_complete: float = Field(
        80.0, ge=0, le=100, description="precedence: a successor above this (%) sets its predecessors to 100 %"
    )
    predecessor_started: float = Field(
        10.0,
        ge=0,
        le=100,
        description="rule (f): a never-seen element resting on one below this (%) that date is not started",
    )
    min_matches: int = Field(500, gt=0, description="fewer matched pairs than this fails the date's registration")
    max_rmse: float = _m(0.05, "fine-registration RMSE above this fails the date (noise is 3-4 cm 1 sigma)", le=0.5)


class SamplingConfig(Section):
    spacing: float = _m(0.03, "virtual-cloud sampling spacing on design surfaces, metres", le=1.0)


class ScannerModel(Section):
    """What the default method assumes of a mobile scanner (HDL-64E-like), for its visibility model."""

    sensor_height: float = _m(2.0, "m above the driven surface", le=10.0)
    elevation_max_deg: float = Field(2.0, description="top of the beam span, degrees")
    elevation_min_deg: float = Field(-24.8, description="bottom of the beam span, degrees")
    max_range: float = _m(80.0, "m", le=1000.0)
    station_spacing: float = _m(2.0, "m between sampled sensor positions along the trajectory", le=50.0)
    azimuth_bin_deg: float = _m(0.5, "depth-map bin: narrow, so a neighbouring surface does not leak in", le=10.0)
    elevation_bin_deg: float = _m(0.4, "depth-map bin: about the beam spacing", le=10.0)
    occluder_margin: float = _m(0.25, "m: a scan return this much closer than the cell hides it", le=5.0)


class CoverageConfig(Section):
    """Tuning of the default method (``method/coverage.py``). Why each value: ``docs/accuracy.md``."""

    cell: float = _m(0.25, "m, design-surface cell edge", le=5.0)
    patch: float = _m(0.75, "m, patches over which the mean offset from the face is judged", le=10.0)
    min_support: int = Field(1, gt=0, description="scan points a covered cell needs")
    min_patch_support: int = Field(8, gt=0, description="scan points a patch needs before its offset is judged")
    max_mean_offset: float = _m(0.025, "m, |mean offset| of a covered patch (form skins stand 3-5 cm proud)", le=0.5)
    max_overlay: float = _m(0.08, "m, thickest layer on a top face still read as resting on built concrete", le=1.0)
    min_normal_agreement: float = Field(0.8, ge=0, le=1, description="|cos| between scan and face normals")
    min_planarity: float = Field(0.5, ge=0, le=1, description="local planarity of a supporting scan point")
    min_expected_returns: float = _m(4.0, "returns an empty cell should have had to count as seen empty", le=1e6)
    bearing_gap: float = _m(0.06, "m, another element's surface this close above an upward face rests on it", le=1.0)
    bearing_reach: float = _m(1.5, "m, a built top this close above a bearing cell proves it built", le=20.0)
    bearing_plan_reach: float = _m(0.2, "m, in plan: the cell right above", le=5.0)
    min_seen_fraction: float = Field(0.25, ge=0, le=1, description="of its faces observed, below: occluded")
    sides_matter: float = Field(0.25, ge=0, description="seen side / seen top area below which forms do not decide")
    min_formed_share: float = Field(0.5, ge=0, le=1, description="of its seen sides in forms, nothing built: in forms")
    min_formed_area: float = _m(1.0, "m² of sides in forms before an element is in forms", ge=0.0, le=1e6)
    max_built_in_forms: float = Field(0.1, ge=0, le=1, description="built / formed area still read as in forms")
    min_seen_empty: float = Field(0.10, ge=0, le=1, description="share of its faces seen empty to say not started")
    registration_voxel: float = _m(0.10, "m, scan thinning for registration", le=2.0)
    design_registration_voxel: float = _m(0.10, "m, design thinning for registration", le=2.0)
    design_registration_grid_phase: float = _m(
        0.0037,
        "m: the design's thinning grid starts before its corner: off the lattice its faces are sampled on, where "
        "a boundary would take a sample in or out with the last bits of the vertices (STL's float32 against IFC)",
        ge=0.0,
        le=1.0,
    )
    registration_grid_phase: tuple[float, float, float] = Field(
        (0.00037, 0.00037, 0.00037),
        description="m: the boundaries of the scan's thinning grid sit this far past multiples of the voxel in the "
        "local frame (off the mm lattice of LAS coordinates, so no point sits on one; results should not depend "
        "on it: benchmarks/grid_phase.py measures how much they do)",
    )
    registration_reach: float = _m(0.5, "m: scan points farther from the design at the start never pair", le=50.0)
    registration_stages: tuple[float, ...] = Field(
        (0.15, 0.10, 0.07, 0.05), min_length=1, description="m, correspondence distance per ICP stage"
    )
    patch_kernels: tuple[float, ...] = Field(
        (0.05, 0.03, 0.015, 0.01), min_length=1, description="m, robust kernel per registration stage"
    )
    trim_rounds: int = Field(4, gt=0, description="ICP rounds, each dropping patches off their faces")
    trim_initial: float = _m(0.03, "m: at the start, a patch this far off its face is not concrete", le=1.0)
    trim_offset: float = _m(0.015, "m: after ICP, a patch this far off its face is not trusted", le=1.0)
    trim_min_points: int = Field(5, gt=0, description="support before a patch can be trimmed")
    trim_passes: int = Field(3, gt=0, description="times the first trim is judged again from the fit")
    trim_pair_points: int = Field(8, gt=0, description="support of each face before a wall's faces are compared")
    trim_thicker: float = _m(0.02, "m: a wall scanned this much thicker than designed is in forms", le=1.0)
    trim_settled: float = _m(0.01, "m, a fit this close to its start is not judged again", le=1.0)
    wall_thickness: float = _m(2.0, "m, the thickest wall whose two faces are compared", le=20.0)
    wall_shift_huber: float = _m(0.01, "m, robust kernel of the walls' shift", le=1.0)
    wall_shift_span: float = Field(0.01, gt=0, le=1, description="of the best-pinned direction's weight")
    wall_agreement: float = _m(0.03, "m: a fit the two-faced walls place farther off has slid", le=1.0)
    wall_settle_pairs: int = Field(
        60, gt=0, description="two-faced wall patches needed before their reading moves a slid fit"
    )
    wall_settle_agreement: float = Field(
        0.8, gt=0, le=1, description="share of those patches that must agree with the reading"
    )
    fit_min_share: float = Field(
        0.25, ge=0, le=1, description="of the scan points near the design a fit pairs, or it collapsed (demo: 40-65 %)"
    )
    wall_settle_passes: int = Field(3, gt=0, description="times a slid fit is moved where the walls say")
    wall_settle_done: float = _m(0.01, "m: walls agreeing this closely with a moved fit stop its moving", le=1.0)


class BasinConfig(Section):
    """The local search before a date's fine registration (``method/local_search.py``, issue 14)."""

    enabled: bool = Field(
        True,
        description="search around the coarse pose before the fine step, and gate the pose (docs/accuracy.md, "
        "the registration sweep)",
    )
    window: float = _m(1.5, "m either side of the coarse pose searched in x, y and z", le=20.0)
    heading_range: float = _m(3.0, "degrees either side of the coarse heading searched", le=45.0)
    heading_step: float = _m(0.5, "degrees between searched headings", le=10.0)
    grid: float = _m(0.2, "m, voxels of the translation search", le=5.0)
    voxel: float = _m(0.2, "m, design and scan thinned to this for the search and its ICP", le=5.0)
    stages: tuple[float, ...] = Field((0.6, 0.4, 0.25, 0.15), min_length=1, description="m, the search's ICP")
    iterations: int = Field(8, gt=0, description="ICP iterations per stage of the search")
    candidates: int = Field(2, gt=0, description="best correlation peaks refined (beside the coarse pose)")
    starts_off: tuple[float, ...] = Field(
        (0.3,),
        description="m: the default method's search also starts its ICP this far from the coarse pose, either way "
        "along x, y and z (from a start a quarter metre off it can settle farther off still: the sweep's 06-22 "
        "x +0.25 m; spr811's start moves only to a correlation peak's pose, its 7 cm pairs refining no start the "
        "search places to a decimetre)",
    )
    near: float = _m(0.5, "m: scan points this close to the design are judged explained or not", le=10.0)
    explain: float = _m(0.07, "m: a scan point this close to a face (normals agreeing) is explained", le=1.0)
    distinct: float = _m(0.3, "m: a pose placing the design this far from the best is a competitor", le=20.0)
    keep_start: float = _m(
        0.15, "m: a best pose this close to the coarse pose leaves the default method's start as it was", le=5.0
    )
    ground_cell: float = _m(1.0, "m, plan cells of the scan's lowest surface (its ground)", le=20.0)
    ground_radius: float = _m(
        8.0, "m: a level surface within ground_height of the lowest scan point this near", le=100.0
    )
    ground_height: float = _m(0.15, "m: ... is ground, and no evidence of the pose (local_search.ground)", le=5.0)


class GateConfig(Section):
    """What a date's pose must show to be accepted (``method/local_search.judge``, issue 14)."""

    max_gap: float = _m(0.10, "m: the fine pose this far from the search's best is not confirmed", le=10.0)
    min_lead: float = Field(
        1.02,
        ge=1,
        le=100,
        description="of two fine poses from two starts, the net (local_search._Fit.net) the "
        "one taken must have over the other's",
    )
    pin_distance: float = _m(0.2, "m: the pose slid this far along the walls' weakest direction ...", le=5.0)
    min_pin: float = Field(0.06, ge=0, le=1, description="... must lose this share of their explained points")
    max_unpinned_move: float = _m(
        0.05, "m: else the registration may place the design at most this far from the coarse pose along it", le=5.0
    )
    profile_distance: float = _m(
        0.3,
        "m: the pose slid this far or farther (to profile_reach) along the walls' weakest direction",
        le=5.0,
    )
    profile_reach: float = _m(0.5, "m: ... to this far, in profile_step steps (local_search._Fit.profile)", le=10.0)
    profile_step: float = _m(0.05, "m", le=1.0)
    min_profile_drop: float = Field(
        0.01, ge=0, le=1, description="along: the pose is pinned too when each way it leaves this share less net"
    )


class AutoRegistrationConfig(Section):
    """Tuning of ``coarse = "auto"`` (``method/auto_registration.py``)."""

    search_voxel: float = _m(0.2, "m: clouds thinned to this for the global search", le=5.0)
    refine_voxel: float = _m(0.05, "m: each date's scan thinned to this (normals estimated at this density)", le=1.0)
    fit_voxel: float = _m(0.1, "m: the pooled scan for the refinement", le=2.0)
    cell: float = _m(0.4, "m: plan image cells", le=10.0)
    heading_step: float = _m(2.0, "degrees", le=45.0)
    vertical: float = Field(0.3, gt=0, le=1, description="|n_z| below this: a vertical surface")
    facing_down: float = Field(0.3, ge=0, le=1, description="design faces with n_z below minus this are unseen")
    peaks_per_heading: int = Field(2, gt=0)
    headings: int = Field(4, gt=0, description="distinct headings taken to 3-D, each with its half-turn twin")
    peaks_in_3d: int = Field(2, gt=0, description="translations per heading refined")
    peak_pool: int = Field(2000, gt=0, description="best correlation cells considered for the distinct peaks")
    grid: float = _m(0.4, "m, voxels of the 3-D translation search", le=10.0)
    coarse_stages: tuple[float, ...] = Field((0.6, 0.3, 0.15), min_length=1, description="m, on the thinned clouds")
    fine_stages: tuple[float, ...] = Field((0.5, 0.3, 0.15, 0.08), min_length=1, description="m, on the 5 cm scan")
    final_stages: tuple[float, ...] = Field((0.15, 0.08, 0.05), min_length=1, description="m, the polish")
    slide_range: float = _m(2.5, "m either side along the weak direction", le=50.0)
    slide_step: float = _m(0.05, "m", le=5.0)
    support_distance: float = _m(0.07, "m: a scan point on a design point", le=1.0)
    normal_agreement: float = Field(0.8, ge=0, le=1)
    score_voxel: float = _m(0.1, "m: design points for scoring, evenly spread", le=2.0)
    refined_poses: int = Field(4, gt=0, description="distinct poses refined at full resolution")
    distinct_translation: float = _m(0.5, "m: two poses farther apart than this differ", le=50.0)
    distinct_rotation: float = _m(1.0, "degrees: ... or turned more than this", le=180.0)
    min_support: float = Field(0.10, ge=0, le=1, description="share of the design the best pose must explain")
    max_runner_up: float = Field(0.95, ge=0, le=1, description="a distinct pose this good as the best: ambiguous")
    max_rmse_ratio: float = _m(1.45, "the best pose this much looser (RMS) than the runner-up: a wrong pose", le=100.0)
    sharp_slide: float = _m(0.5, "m: the best pose slid this far along its weak direction ...", le=50.0)
    max_slid_support: float = Field(0.90, ge=0, le=1, description="... must explain less than this share")
    min_pinning: int = Field(30, ge=0, description="scoring points across the weak direction: below, nothing pins")
    reach_margin: float = _m(0.3, "m: how far an ICP may move a point beyond its widest correspondence", le=10.0)
    fit_points: int = Field(50_000, gt=0, description="scan points a refinement fit uses at most")
    polish_points: int = Field(300_000, gt=0, description="... and the last fit of a finalist")
    trajectory_points: int = Field(1_000_000, gt=0, description="a date's drive is recovered from at most this many")


class UnitsCheckConfig(Section):
    """How a project's ``units`` is checked against its data (``method/units.py``; why each value:
    ``docs/reliability.md``, "Units"). A CRS in the scan files always decides; these judge files without one."""

    evidence: bool = Field(
        True, description="without a CRS in the files, judge the units from the data (false: trust units)"
    )
    noise_neighbours: int = Field(
        30, gt=5, description="scan points in each neighbourhood of the planar fits (its nearest neighbours)"
    )
    noise_neighbourhoods: int = Field(
        5000, gt=0, description="neighbourhoods fitted, their centres spread evenly over the scan's points"
    )
    noise_min_spread: float = Field(
        1 / 6, gt=0, lt=1, description="a neighbourhood's in-plane sigma at least this times its radius (not a line)"
    )
    noise_flatness: float = Field(
        1 / 3,
        gt=0,
        le=1,
        description="a neighbourhood's sigma across at most this times its in-plane sigma (a surface)",
    )
    noise_quantile: float = Field(
        0.25, gt=0, lt=1, description="the neighbourhoods' noise taken at this quantile (the flattest)"
    )
    noise_min_neighbourhoods: int = Field(
        100, gt=0, description="fewer surface neighbourhoods than this: no verdict from the noise"
    )
    noise_points: int = Field(200_000, gt=0, description="scan points the noise is measured on at most (every k-th)")
    noise_min: float = _m(0.0007, "m: planar-fit noise below this is no lidar scan read in its own units", le=1.0)
    noise_max: float = _m(0.03, "m: planar-fit noise above this is no lidar scan read in its own units", le=1.0)
    control_scale_tolerance: float = Field(
        0.05, gt=0, lt=0.5, description="control points' scan/design spread within this of 3.281 or 0.3048: units mixed"
    )


# What Dagster accepts as an asset owner (anything else would stop the code location from loading).
Owner = Annotated[str, Field(pattern=r"^(team:[A-Za-z0-9_-]+|[^@\s]+@[^@\s]+\.[^@\s]+)$")]
Recipient = Annotated[str, Field(pattern=r"^[^@\s]+@[^@\s]+$")]


class MonitoringConfig(Section):
    """What ops staff are told, in the Dagster UI (asset checks) and by alerts (README, "Operating it in
    Dagster"). It changes no result: the checks read it, the method never does."""

    scan_every_days: int = Field(
        0, ge=0, le=366, description="days expected between scans: a newer scan missing after that is overdue (0: none)"
    )
    min_confidence: float = Field(
        0.5, ge=0, le=1, description="an element seen on less than this share of its faces is flagged on its date"
    )
    owners: tuple[Owner, ...] = Field(
        (), description="asset owners shown in the UI: e-mail addresses or team:name (default: team:ops)"
    )
    alert_webhook: str = Field(
        "",
        pattern=r"^(https?://\S+)?$",
        description="URL a JSON alert is POSTed to (with $PROGRESS_PIPELINE_ALERT_WEBHOOK)",
    )
    alert_email: tuple[Recipient, ...] = Field(
        (), description="addresses every alert is mailed to (with $PROGRESS_PIPELINE_ALERT_EMAIL)"
    )


class ScheduleConfig(Section):
    """How tasks of a P6 / MS Project schedule name the design element they produce (io/schedules.py)."""

    element_field: str = Field(
        "",
        pattern=r"^(\S.*\S|\S)?$",
        description="activity code / user-defined field (P6) or custom field alias or name (MS Project) holding each task's element",
    )


class ProjectConfig(Section):
    name: str = Field(pattern=NAME_PATTERN, max_length=63, description="[a-z0-9-]+, used in partition names, paths")
    units: Units = Field("m", description="unit of every coordinate in design/, scans/, control_points.csv")
    method: MethodName = Field(DEFAULT_METHOD, description="coverage (default) | spr811 (the report's, faithfully)")
    registration: RegistrationConfig = RegistrationConfig()
    thresholds: Thresholds = Thresholds()
    sampling: SamplingConfig = SamplingConfig()
    scanner: ScannerModel = ScannerModel()
    coverage: CoverageConfig = CoverageConfig()
    auto_registration: AutoRegistrationConfig = AutoRegistrationConfig()
    units_check: UnitsCheckConfig = UnitsCheckConfig()
    basin: BasinConfig = BasinConfig()
    gate: GateConfig = GateConfig()
    schedule: ScheduleConfig = ScheduleConfig()
    monitoring: MonitoringConfig = MonitoringConfig()

    @property
    def unit_scale(self) -> float:
        """Factor that converts project units to metres."""
        return UNIT_TO_METRES[self.units]

    def replace(self, **sections) -> ProjectConfig:
        """A copy with some keys replaced (``registration={"coarse": "auto"}`` merges into that section)."""
        update = {}
        for key, value in sections.items():
            current = getattr(self, key)
            update[key] = current.model_copy(update=value) if isinstance(value, dict) else value
        return self.model_copy(update=update)

    def to_dict(self) -> dict:
        return self.model_dump(mode="json")

    @classmethod
    def from_dict(cls, data: dict) -> ProjectConfig:
        """The inverse of ``to_dict`` (lax: JSON has lists where the model has tuples)."""
        return cls.model_validate(data, strict=False)


assert set(METHODS) == set(MethodName.__args__) and set(COARSE_MODES) == set(CoarseMode.__args__)
