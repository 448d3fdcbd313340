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
    global_id: str | None = None  # the IFC GlobalId when the design is an IFC model


@dataclass(frozen=True)
class Task:
    """One task of a task schedule (IFC work schedule, P6, MS Project): its planned window, whole days (the
    finish day counts as worked), and the design elements it produces."""

    task_id: str  # P6 Activity ID, MS Project UID, IFC Identification or GlobalId
    name: str
    start: dt.date
    finish: dt.date
    elements: tuple[str, ...]
    global_id: str | None = None  # IfcTask GlobalId (progress.ifc writes its actual times back)

    @property
    def days(self) -> int:
        return (self.finish - self.start).days + 1


@dataclass(frozen=True)
class DesignSource:
    """Where the design came from and how it was placed: for an IFC model its schema, length unit and the
    coordinate operation applied (engineering metres -> projected CRS metres), for the run's reports."""

    kind: str  # "meshes" | "ifc"
    path: Path
    schema: str = ""
    length_unit_m: float = 1.0  # one file length unit in metres
    conversion: str = "none"  # IfcMapConversion | IfcMapConversionScaled | IfcRigidOperation | none
    target_crs: str = ""
    to_world: np.ndarray = field(default_factory=lambda: np.eye(4))  # rigid: engineering metres -> CRS metres
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)  # the conversion's scale, applied to the vertices
    schedule: str = ""  # the task schedule the plan came from: "" (schedule.csv), ifc, xer, mspdi
    project_global_id: str = ""  # the IfcProject's GlobalId (BCF topics name the model by it)

    def describe(self) -> str:
        """One line: what was read and the georeference used."""
        if self.kind != "ifc":
            return f"design: meshes in {self.path}"
        if self.conversion == "none":
            where = "no map conversion (engineering coordinates used as they are)"
        else:
            e, n, h = self.to_world[:3, 3]
            scale = " ".join(f"{v:.9g}" for v in sorted(set(self.scale)))
            angle = float(np.degrees(np.arctan2(self.to_world[1, 0], self.to_world[0, 0])))
            where = (
                f"{self.conversion} to {self.target_crs or 'an unnamed CRS'}: origin at E {e:.3f} N {n:.3f} "
                f"H {h:.3f} m, x axis {angle:.6f} deg from east, scale {scale}"
            )
        return f"design: {self.path.name} ({self.schema}, length unit {self.length_unit_m:g} m); {where}"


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
    tasks: tuple[Task, ...] = ()  # the task schedule the plan came from (none with schedule.csv)
    design_source: DesignSource | None = None
    # design frame -> scan frame (both local origins) from the design's map conversion; coarse = "none" uses it
    crs_transform: np.ndarray | None = None
    warnings: tuple[str, ...] = ()  # one line each: what of the inputs could not be used (the CLI prints them)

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
