"""Fine registration for the default method: robust point-to-plane ICP of the scan onto the design surfaces.

The design's exact face normals make the plane metric free, and it converges in a few iterations on the
planar faces where point-to-point ICP crawls. Correspondences must agree in normal direction and are
weighted by a Geman-McClure kernel inside a correspondence distance that shrinks stage by stage, so
terrain, formwork and vehicles near the design pull little.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from .neighbours import Tree, morton_order
from .transforms import apply, from_rotation_translation

STAGES = (0.30, 0.15, 0.10, 0.07)  # correspondence distances, metres


@dataclass(frozen=True)
class PlaneIcpResult:
    transform: np.ndarray  # 4x4 moving (scan) -> fixed (design)
    rmse: float  # metres, point-to-plane residual RMS over final inliers
    inliers: int
    iterations: int
    converged: bool


NORMALS_CHUNK = 400_000  # query points per block: bounds the (chunk, k, 3) neighbour array to ~115 MB


def estimate_normals(
    points: np.ndarray, neighbours: int = 12, tree: Tree | None = None, subset: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """PCA normals (unit, unoriented) and planarity (1 - smallest/middle eigenvalue ratio) per point.

    The neighbourhoods are the ``neighbours`` nearest points of ``points`` (``tree`` must be built over
    ``points`` when given). ``subset`` (indices) computes them only for those points — the others' values are
    never looked at by the callers — returned in the order of ``subset``. Queries run block by block in
    Morton order (cache-friendly, bounded memory), results land in the caller's order."""
    tree = tree if tree is not None else Tree(points)
    wanted = np.arange(len(points)) if subset is None else np.asarray(subset, dtype=np.intp)
    m = len(wanted)
    normals = np.empty((m, 3))
    planarity = np.empty(m)
    if m == 0:
        return normals, planarity
    k = min(neighbours, len(points))
    order = morton_order(points[wanted]) if m >= 50_000 else np.arange(m)
    for start in range(0, m, NORMALS_CHUNK):
        pos = order[start : start + NORMALS_CHUNK]
        _, idx = tree.query(points[wanted[pos]], k=k, ordered=True)
        nbrs = points[idx.reshape(len(pos), k)]  # (n, k, 3)
        centred = nbrs - nbrs.mean(axis=1, keepdims=True)
        cov = np.matmul(centred.transpose(0, 2, 1), centred) / k
        eigval, eigvec = np.linalg.eigh(cov)  # ascending
        normals[pos] = eigvec[:, :, 0]
        planarity[pos] = 1.0 - eigval[:, 0] / np.maximum(eigval[:, 1], 1e-18)
    return normals, planarity


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Indices of one point per occupied voxel (the first), deterministic, in increasing order.

    First occurrences come from a hash table (pandas), 4-5x faster than numpy's sort-based unique; the same
    indices."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.intp)
    cells = np.floor((points - points.min(axis=0)) / voxel).astype(np.int64)
    dims = cells.max(axis=0) + 1
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    return np.flatnonzero(~pd.Series(keys, copy=False).duplicated(keep="first").to_numpy())


def point_to_plane_icp(
    moving: np.ndarray,
    moving_normals: np.ndarray,
    fixed_tree: Tree,
    fixed_points: np.ndarray,
    fixed_normals: np.ndarray,
    initial: np.ndarray,
    stages: tuple[float, ...] = STAGES,
    iterations_per_stage: int = 15,
    tolerance: float = 1e-4,
    min_normal_agreement: float = 0.7,
    fixed_patches: np.ndarray | None = None,
    patch_kernels: tuple[float, ...] | None = None,
) -> PlaneIcpResult:
    """``fixed_patches`` (patch id per fixed point) with ``patch_kernels`` (one per stage) add a patch-level
    Geman-McClure weight on each patch's mean residual: a coherent surface a few cm off the design (a form
    skin, gravel under a slab top) is down-weighted as a whole, which a per-point kernel cannot do when
    the offset is within the scanner noise."""
    transform = initial.copy()
    order = morton_order(apply(transform, moving))  # query locality; the moving points shift by cm at most
    total = 0
    converged = False
    rmse, inliers = float("inf"), 0
    for stage, distance in enumerate(stages):
        kernel = distance / 3.0
        for _ in range(iterations_per_stage):
            total += 1
            current = apply(transform, moving)
            d, j = fixed_tree.query_in_order(current, order, distance_upper_bound=distance)
            ok = np.isfinite(d)
            n_fixed = fixed_normals[j[ok]]
            n_moving = np.einsum("ij,kj->ik", moving_normals[ok], transform[:3, :3])
            ok_idx = np.flatnonzero(ok)[np.abs(np.einsum("ij,ij->i", n_fixed, n_moving)) >= min_normal_agreement]
            if len(ok_idx) < 6:
                return PlaneIcpResult(transform, float("inf"), len(ok_idx), total, False)
            p = current[ok_idx]
            q = fixed_points[j[ok_idx]]
            n = fixed_normals[j[ok_idx]]
            residual = np.einsum("ij,ij->i", p - q, n)
            weight = 1.0 / (1.0 + (residual / kernel) ** 2) ** 2  # Geman-McClure
            if fixed_patches is not None:
                pid = fixed_patches[j[ok_idx]]
                n_patch = int(fixed_patches.max()) + 1
                cnt = np.bincount(pid, minlength=n_patch)
                mean = np.bincount(pid, residual, minlength=n_patch) / np.maximum(cnt, 1)
                pk = patch_kernels[stage]
                weight = weight / (1.0 + (mean[pid] / pk) ** 2) ** 2
            centre = p.mean(axis=0)  # rotate about the centroid: better conditioned than the frame origin
            a = np.hstack([np.cross(p - centre, n), n])
            h = (a * weight[:, None]).T @ a
            g = (a * weight[:, None]).T @ (-residual)
            x = np.linalg.solve(h + 1e-9 * np.eye(6), g)
            rotation = Rotation.from_rotvec(x[:3]).as_matrix()
            step = from_rotation_translation(rotation, centre + x[3:] - rotation @ centre)
            transform = step @ transform
            rmse, inliers = float(np.sqrt(np.mean(residual**2))), len(ok_idx)
            if np.linalg.norm(x[3:]) < tolerance and np.linalg.norm(x[:3]) < tolerance:
                converged = True
                break
    return PlaneIcpResult(transform, rmse, inliers, total, converged)
