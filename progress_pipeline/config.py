"""Typed configuration of a project (what project.toml holds), passed down explicitly — no globals."""

from __future__ import annotations

from dataclasses import dataclass, field

UNIT_TO_METRES = {"m": 1.0, "ft": 0.3048, "us-ft": 1200.0 / 3937.0}
COARSE_MODES = ("control-points", "none", "auto")
METHODS = ("coverage", "spr811")  # coverage: the default surface-coverage method; spr811: the report's
DEFAULT_METHOD = "coverage"


@dataclass(frozen=True)
class Thresholds:
    """Distances in metres, percentages in percent. Defaults are the report's."""

    match: float = 0.07  # NN matching / segmentation distance (report 4.1.2.1)
    cluster: float = 1.5  # Euclidean clustering of top slices (appendix, pcsegdist)
    top_slice: float = 0.07  # thickness of the top slice below an element's highest point (appendix)
    successor_complete: float = 80.0  # precedence rule: successor above this -> predecessors 100 %
    min_matches: int = 500  # fewer matched pairs than this fails the date's registration
    max_rmse: float = 0.05  # fine-registration RMSE above this fails the date (noise is 3-4 cm 1 sigma)


@dataclass(frozen=True)
class SamplingConfig:
    spacing: float = 0.03  # virtual-cloud sampling spacing on design surfaces, metres


@dataclass(frozen=True)
class RegistrationConfig:
    coarse: str = "control-points"
    icp_tolerance: float = 1e-6  # stop when the change between iterations falls below this
    icp_max_iterations: int = 200
    crop_margin: float = 3.0  # keep scan points within this distance of the coarse-aligned design's box


@dataclass(frozen=True)
class ScheduleConfig:
    element_field: str = ""  # P6 activity code / UDF or MS Project custom field naming each task's element


@dataclass(frozen=True)
class ProjectConfig:
    name: str
    units: str = "m"
    method: str = DEFAULT_METHOD
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    thresholds: Thresholds = field(default_factory=Thresholds)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)

    @property
    def unit_scale(self) -> float:
        """Factor that converts project units to metres."""
        return UNIT_TO_METRES[self.units]
