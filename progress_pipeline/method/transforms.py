"""4x4 homogeneous rigid transforms: apply, compose, and measure them."""

from __future__ import annotations

import numpy as np

from .arrays import column_max, column_min


def apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to (N, 3) points.

    By einsum, not matmul: a tall (N, 3) x (3, 3) product is where multi-threaded OpenBLAS is at its worst
    (0.1 s single-threaded, 0.3-1 s with its threads on a busy 2-core machine, for 3 M points; the strided
    rotation view alone made matmul 15x slower); einsum's own loop takes ~0.1 s whatever the load."""
    out = np.einsum("ij,kj->ik", points, transform[:3, :3])
    out += transform[:3, 3]
    return out


def parse_matrix(text) -> np.ndarray:
    """A 4x4 transform from its 16 row-major numbers separated by spaces (the registration tables' column).
    Raises ValueError (or TypeError) when it is not that."""
    return np.array([float(x) for x in str(text).split()], dtype=np.float64).reshape(4, 4)


def from_rotation_translation(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = translation
    return t


def rotation_angle(transform: np.ndarray) -> float:
    """Angle of the rotation part, radians.

    As atan2(sin, cos), sin from the skew part (|R - R^T| = 2 sqrt(2) sin): accurate for tiny angles, where
    arccos((trace - 1) / 2) only knows 0 or ~1e-6 degrees (cos differs from 1 by less than float64
    resolution) and so decided an ICP tolerance of 1e-6 degrees by rounding noise."""
    r = np.asarray(transform, dtype=np.float64)[:3, :3]
    cos = (np.trace(r) - 1.0) / 2.0
    sin = np.linalg.norm(r - r.T) / (2.0 * np.sqrt(2.0))
    return float(np.arctan2(sin, cos))


def rotation_angle_deg(transform: np.ndarray) -> float:
    """Angle of the rotation part, degrees (``rotation_angle``)."""
    return float(np.degrees(rotation_angle(transform)))


def rigid_fit_from_moments(h: np.ndarray, cs: np.ndarray, ct: np.ndarray) -> np.ndarray:
    """Least-squares rigid transform taking source points onto paired target points (SVD, Arun/Umeyama),
    from the pairs' cross-covariance ``h`` = sum (s - cs)(t - ct)^T and the two centroids."""
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return from_rotation_translation(rotation, ct - rotation @ cs)


def rotation_z(degrees: float) -> np.ndarray:
    """3x3 rotation about the vertical axis (counter-clockwise seen from above)."""
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose_gap(a: np.ndarray, b: np.ndarray, vertices: np.ndarray, shift=0.0) -> tuple[float, float]:
    """How far two design -> scan transforms place the design apart: the largest vertex displacement (m;
    ``shift`` is added to ``b``'s side, for another local scan origin) and the angle between (degrees)."""
    moved = np.linalg.norm(apply(b, vertices) + shift - apply(a, vertices), axis=1).max()
    return float(moved), rotation_angle_deg(np.linalg.inv(a) @ b)


def box_corners(points: np.ndarray) -> np.ndarray:
    """The eight corners of the points' axis-aligned bounding box (what ``pose_gap`` measures a pose by)."""
    lo, hi = column_min(points), column_max(points)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
