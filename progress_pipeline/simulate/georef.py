"""Georeferencing of the demo: design frame -> scan CRS (UTM-like metres), and the per-date drift.

scan coordinates = G @ D_date @ design coordinates (4x4 homogeneous), where G is the true design -> world
transform (a rotation about z by the bridge's bearing and a UTM-like translation) and D_date a small
rigid error of that date's GNSS/IMU solution, rotating about the middle of the deck. Control points are
surveyed: G @ p plus picking noise, so coarse registration recovers G and leaves D for fine registration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# The scans' CRS as the demo's LAS files carry it (LAS 1.4 WKT record, as mobile-lidar deliverables do): its
# eastings and northings are NAD83 / UTM zone 10N's (Oregon), metres; the IFC model's map conversion names it too.
SCAN_CRS_EPSG = 26910
SCAN_CRS_WKT = (
    'PROJCS["NAD83 / UTM zone 10N",GEOGCS["NAD83",DATUM["North_American_Datum_1983",SPHEROID["GRS 1980",6378137,'
    '298.257222101,AUTHORITY["EPSG","7019"]],AUTHORITY["EPSG","6269"]],PRIMEM["Greenwich",0,AUTHORITY["EPSG","8901"]],'
    'UNIT["degree",0.0174532925199433,AUTHORITY["EPSG","9122"]],AUTHORITY["EPSG","4269"]],'
    'PROJECTION["Transverse_Mercator"],PARAMETER["latitude_of_origin",0],PARAMETER["central_meridian",-123],'
    'PARAMETER["scale_factor",0.9996],PARAMETER["false_easting",500000],PARAMETER["false_northing",0],'
    'UNIT["metre",1,AUTHORITY["EPSG","9001"]],AXIS["Easting",EAST],AXIS["Northing",NORTH],AUTHORITY["EPSG","26910"]]'
)

# Drift magnitudes at drift scale 1 (each component is drawn with a random sign and 40-100 % of this).
DRIFT_TRANSLATION_M = 0.03
DRIFT_YAW_DEG = 0.05
DRIFT_TILT_DEG = 0.02


@dataclass(frozen=True)
class Georef:
    bearing_deg: float = 17.0  # direction of the design x axis (bridge axis, south -> north), from grid north
    origin: tuple[float, float, float] = (497_210.0, 4_943_460.0, 60.0)  # world position of the design origin

    def matrix(self) -> np.ndarray:
        """4x4 design -> world: design x maps to (sin b, cos b), design y to (-cos b, sin b)."""
        a = math.radians(90.0 - self.bearing_deg)
        T = np.eye(4)
        T[:3, :3] = rotation_zyx(a, 0.0, 0.0)
        T[:3, 3] = self.origin
        return T


def rotation_zyx(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """R = Rz(yaw) @ Ry(pitch) @ Rx(roll), radians."""
    cz, sz = math.cos(yaw), math.sin(yaw)
    cy, sy = math.cos(pitch), math.sin(pitch)
    cx, sx = math.cos(roll), math.sin(roll)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1.0]])
    Ry = np.array([[cy, 0, sy], [0, 1.0, 0], [-sy, 0, cy]])
    Rx = np.array([[1.0, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return Rz @ Ry @ Rx


@dataclass(frozen=True)
class Drift:
    """A date's georeferencing error in the design frame: rotation about ``pivot``, then translation."""

    translation: tuple[float, float, float]
    yaw_deg: float
    pitch_deg: float
    roll_deg: float
    pivot: tuple[float, float, float]

    def matrix(self) -> np.ndarray:
        R = rotation_zyx(math.radians(self.yaw_deg), math.radians(self.pitch_deg), math.radians(self.roll_deg))
        c = np.asarray(self.pivot, dtype=np.float64)
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = c - R @ c + np.asarray(self.translation, dtype=np.float64)
        return T


def random_drift(rng: np.random.Generator, pivot: np.ndarray, scale: float = 1.0) -> Drift:
    def draw(limit: float) -> float:
        return float(rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 1.0) * limit * scale)

    t = tuple(draw(DRIFT_TRANSLATION_M) for _ in range(3))
    return Drift(
        translation=t,
        yaw_deg=draw(DRIFT_YAW_DEG),
        pitch_deg=draw(DRIFT_TILT_DEG),
        roll_deg=draw(DRIFT_TILT_DEG),
        pivot=tuple(float(v) for v in pivot),
    )


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to (N, 3) points, float64."""
    p = np.asarray(points, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def apply_relative(T: np.ndarray, points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """T applied to points, minus ``origin``, without ever forming large coordinates in float32."""
    return np.asarray(points, dtype=np.float64) @ T[:3, :3].T + (T[:3, 3] - np.asarray(origin, dtype=np.float64))


def invert(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out
