"""4x4 homogeneous rigid transforms: apply, compose, and measure them."""

from __future__ import annotations

import numpy as np


def apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to (N, 3) points.

    By einsum, not matmul: a tall (N, 3) x (3, 3) product is where multi-threaded OpenBLAS is at its worst
    (0.1 s single-threaded, 0.3-1 s with its threads on a busy 2-core machine, for 3 M points; the strided
    rotation view alone made matmul 15x slower); einsum's own loop takes ~0.1 s whatever the load."""
    out = np.einsum("ij,kj->ik", points, transform[:3, :3])
    out += transform[:3, 3]
    return out


def from_rotation_translation(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = translation
    return t


def rotation_angle_deg(transform: np.ndarray) -> float:
    """Angle of the rotation part, degrees."""
    cos = (np.trace(transform[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def rigid_fit(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Least-squares rigid transform taking ``source`` onto ``target`` (paired rows), via SVD (Arun/Umeyama)."""
    cs, ct = source.mean(axis=0), target.mean(axis=0)
    h = (source - cs).T @ (target - ct)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return from_rotation_translation(rotation, ct - rotation @ cs)
