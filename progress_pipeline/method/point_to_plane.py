"""Fine registration for the default method: robust point-to-plane ICP of the scan onto the design surfaces.

The design's exact face normals make the plane metric free, and it converges in a few iterations on the
planar faces where point-to-point ICP crawls. Correspondences must agree in normal direction and are
weighted by a Geman-McClure kernel inside a correspondence distance that shrinks stage by stage, so
terrain, formwork and vehicles near the design pull little.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .neighbours import NearestTracker, Tree, morton_order
from .transforms import apply, from_rotation_translation

STAGES = (0.30, 0.15, 0.10, 0.07)  # correspondence distances, metres


@dataclass(frozen=True)
class PlaneIcpResult:
    transform: np.ndarray  # 4x4 moving (scan) -> fixed (design)
    rmse: float  # metres, point-to-plane residual RMS over final inliers
    inliers: int
    iterations: int
    converged: bool


NORMALS_CHUNK = 250_000  # query points per block: bounds the (chunk, k) neighbour arrays to ~24 MB each
PARALLEL_BLOCK = 20_000  # fewer query points than twice this are one block (threads would cost more than they save)


def estimate_normals(
    points: np.ndarray, neighbours: int = 12, subset: np.ndarray | None = None, presorted: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """PCA normals (unit, unoriented) and planarity (1 - smallest/middle eigenvalue ratio) per point.

    The neighbourhood of a point is its ``neighbours`` nearest points of ``points`` (itself included).
    ``subset`` (indices) computes them only for those points, returned in the order of ``subset``; the
    callers never look at the others'. ``presorted``: ``points`` are already in Morton order.

    For speed (same values to ~1e-12): the KD-tree is built over the points in Morton order and queried in
    that order, so tree walks and neighbour gathers stay in cache; the covariance is accumulated per
    coordinate from neighbour offsets to the query point (centimetres, no cancellation); its smallest
    eigenpair comes in closed form (trigonometric solution of the characteristic cubic, eigenvector as the
    largest cross product of two rows of A - e0 I), ~10x faster than batched LAPACK eigh."""
    n = len(points)
    wanted = np.arange(n) if subset is None else np.asarray(subset, dtype=np.intp)
    m = len(wanted)
    normals = np.empty((m, 3))
    planarity = np.empty(m)
    if m == 0:
        return normals, planarity
    k = min(neighbours, n)
    if presorted:
        in_order, wanted_rank = np.ascontiguousarray(points), wanted
    else:
        perm = morton_order(points)
        in_order = points[perm]
        rank = np.empty(n, dtype=np.intp)
        rank[perm] = np.arange(n)
        wanted_rank = rank[wanted]
    coords = np.ascontiguousarray(in_order.T)  # (3, n)
    tree = Tree(in_order)
    order = np.argsort(wanted_rank)
    # Blocks on two threads, each its KD-tree query (C, the lock released) then its moments (numpy, released
    # too): every point's normal is its own rows' arithmetic, so the blocks' split does not change a value.
    chunk = min(NORMALS_CHUNK, max(PARALLEL_BLOCK, -(-m // 2)))
    starts = list(range(0, m, chunk))

    def block(start):
        pos = order[start : start + chunk]
        query = tree.points[wanted_rank[pos]]
        idx = tree.query(query, k=k, ordered=True)[1]
        _block_normals(coords, query, idx.reshape(len(pos), k), k, pos, normals, planarity)

    if len(starts) == 1:
        block(0)
    else:
        with ThreadPoolExecutor(2) as pool:
            list(pool.map(block, starts))
    return normals, planarity


def _block_normals(coords, query, idx, k, pos, normals, planarity) -> None:
    """Covariance of each query point's neighbours (offsets to the query point, per coordinate) and its
    smallest eigenpair, written at ``pos``."""
    x, y, z = (np.take(coords[axis], idx) - query[:, axis : axis + 1] for axis in range(3))
    mx, my, mz = x.mean(axis=1), y.mean(axis=1), z.mean(axis=1)
    a00 = np.einsum("nk,nk->n", x, x) / k - mx * mx
    a11 = np.einsum("nk,nk->n", y, y) / k - my * my
    a22 = np.einsum("nk,nk->n", z, z) / k - mz * mz
    a01 = np.einsum("nk,nk->n", x, y) / k - mx * my
    a02 = np.einsum("nk,nk->n", x, z) / k - mx * mz
    a12 = np.einsum("nk,nk->n", y, z) / k - my * mz
    normals[pos], planarity[pos] = _smallest_eigenpair(a00, a11, a22, a01, a02, a12)


def _smallest_eigenpair(a00, a11, a22, a01, a02, a12) -> tuple[np.ndarray, np.ndarray]:
    """Unit eigenvector of the smallest eigenvalue and 1 - e0/e1 of symmetric 3x3 matrices given by their six
    entries (arrays). Eigenvalues by the trigonometric method (Smith 1961); the eigenvector as the longest
    cross product of two rows of A - e0 I, exact whenever e0 is simple (planarity > 0)."""
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)) / 6.0)
    det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(p > 0, det / (2.0 * p**3), 0.0)
    phi = np.arccos(np.clip(r, -1.0, 1.0)) / 3.0
    e2 = q + 2.0 * p * np.cos(phi)
    e0 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    e1 = 3.0 * q - e0 - e2
    r00, r11, r22 = a00 - e0, a11 - e0, a22 - e0
    c01 = (a01 * a12 - a02 * r11, a02 * a01 - r00 * a12, r00 * r11 - a01 * a01)  # row 0 x row 1
    c02 = (a01 * r22 - a02 * a12, a02 * a02 - r00 * r22, r00 * a12 - a01 * a02)  # row 0 x row 2
    c12 = (r11 * r22 - a12 * a12, a12 * a02 - a01 * r22, a01 * a12 - r11 * a02)  # row 1 x row 2
    n01 = c01[0] ** 2 + c01[1] ** 2 + c01[2] ** 2
    n02 = c02[0] ** 2 + c02[1] ** 2 + c02[2] ** 2
    n12 = c12[0] ** 2 + c12[1] ** 2 + c12[2] ** 2
    use02 = n02 > n01
    best = np.where(use02, n02, n01)
    use12 = n12 > best
    best = np.where(use12, n12, best)
    vector = np.empty((len(q), 3))
    for i in range(3):
        vector[:, i] = np.where(use12, c12[i], np.where(use02, c02[i], c01[i]))
    vector /= np.sqrt(np.maximum(best, 1e-300))[:, None]
    return vector, 1.0 - e0 / np.maximum(e1, 1e-18)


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
    oriented: bool = False,
    fixed_patches: np.ndarray | None = None,
    patch_kernels: tuple[float, ...] | None = None,
) -> PlaneIcpResult:
    """``fixed_patches`` (patch id per fixed point) with ``patch_kernels`` (one per stage) add a patch-level
    Geman-McClure weight on each patch's mean residual: a coherent surface a few cm off the design (a form
    skin, gravel under a slab top) is down-weighted as a whole, which a per-point kernel cannot do when
    the offset is within the scanner noise. ``oriented``: the moving normals face the sensor and the fixed
    ones outward, so a scan face must not match the back of a design face (signed agreement)."""
    transform = initial.copy()
    n_patch = int(fixed_patches.max()) + 1 if fixed_patches is not None and len(fixed_patches) else 0
    # Correspondences: only points whose nearest design point may have changed are queried again (exact).
    nearest = NearestTracker(fixed_tree, morton_order(apply(transform, moving)))
    total = 0
    converged = False
    rmse, inliers = float("inf"), 0
    for stage, distance in enumerate(stages):
        kernel = distance / 3.0
        for _ in range(iterations_per_stage):
            total += 1
            current = apply(transform, moving)
            d, j = nearest.query(current, distance, transform=transform)
            ok = np.isfinite(d)
            n_fixed = fixed_normals[j[ok]]
            n_moving = np.einsum("ij,kj->ik", moving_normals[ok], transform[:3, :3])
            agreement = np.einsum("ij,ij->i", n_fixed, n_moving)
            agree = np.flatnonzero((agreement if oriented else np.abs(agreement)) >= min_normal_agreement)
            ok_idx = np.flatnonzero(ok)[agree]
            if len(ok_idx) < 6:
                return PlaneIcpResult(transform, float("inf"), len(ok_idx), total, False)
            p = current[ok_idx]
            q = fixed_points[j[ok_idx]]
            n = n_fixed[agree]
            residual = np.einsum("ij,ij->i", p - q, n)
            weight = 1.0 / (1.0 + (residual / kernel) ** 2) ** 2  # Geman-McClure
            if fixed_patches is not None:
                pid = fixed_patches[j[ok_idx]]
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


def plane_residual(
    moving: np.ndarray,
    moving_normals: np.ndarray,
    fixed_tree: Tree,
    fixed_points: np.ndarray,
    fixed_normals: np.ndarray,
    transform: np.ndarray,
    distance: float,
    min_normal_agreement: float = 0.7,
) -> tuple[float, int]:
    """(RMS point-to-plane residual, pairs) of ``moving`` under ``transform``, paired as the last stage of
    ``point_to_plane_icp`` pairs them (nearest within ``distance``, normals agreeing): the figures of a pose
    that was not fitted (a fit moved where other evidence puts it)."""
    current = apply(transform, moving)
    d, j = fixed_tree.query(current, k=1, distance_upper_bound=distance)
    ok = np.flatnonzero(np.isfinite(d))
    n_fixed = fixed_normals[j[ok]]
    agreement = np.abs(np.einsum("ij,ij->i", n_fixed, moving_normals[ok] @ transform[:3, :3].T))
    ok = ok[agreement >= min_normal_agreement]
    if len(ok) == 0:
        return float("inf"), 0
    residual = np.einsum("ij,ij->i", current[ok] - fixed_points[j[ok]], fixed_normals[j[ok]])
    return float(np.sqrt(np.mean(residual**2))), len(ok)
