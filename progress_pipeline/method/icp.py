"""Step 4: fine registration by point-to-point ICP (Besl & McKay), as MATLAB's pcregistericp in the report:
all closest-point pairs are used, and iterations stop when the change of the transform between two
iterations falls below the tolerance (1e-6 in translation, metres, and rotation, degrees).

The closest-point queries are the cost (every moving point, every iteration, unbounded as the algorithm
wants). They are made cheap without changing a single pair: the fixed cloud is queried without its
duplicates (the report's subsampled as-built cloud repeats a scan point for every virtual point matched to
it; same coordinates); the moving cloud is visited in Morton order (cache-friendly); and between
iterations only the points whose closest point may have changed are queried again
(``neighbours.RigidNearest``: late iterations move the cloud by micrometres).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .matching import NeighbourIndex
from .neighbours import RigidNearest, morton_order
from .transforms import apply, rigid_fit_from_moments, rotation_angle_deg


@dataclass(frozen=True)
class IcpResult:
    transform: np.ndarray  # 4x4, moving -> fixed
    rmse: float  # metres, over the final closest-point pairs
    iterations: int
    converged: bool


def point_to_point_icp(
    moving: np.ndarray,
    fixed: np.ndarray | NeighbourIndex,
    tolerance: float = 1e-6,
    max_iterations: int = 200,
    initial: np.ndarray | None = None,
) -> IcpResult:
    """Besl-McKay ICP: every moving point paired with its closest fixed point, the least-squares rigid fit of
    the pairs (SVD of their cross-covariance), until the step falls below ``tolerance``.

    Same pairs and fits as the textbook loop, organised for speed: the moving cloud is visited in Morton
    order; the closest points come from ``RigidNearest`` (only points whose closest point may have changed
    are moved and queried); and the fit's sums over the pairs, sum m' t'^T and sum t' (m' the moving points
    about their centroid, t' the fixed ones about theirs), are updated for the pairs that changed instead of
    recomputed: with the moving points rigid, the current cross-covariance is R (sum m' t'^T - sum m' mean t'^T)
    and the current centroid R mean m + t."""
    index = fixed if isinstance(fixed, NeighbourIndex) else NeighbourIndex(fixed)
    transform = np.eye(4) if initial is None else initial.copy()
    moving = moving[morton_order(apply(transform, moving))]
    n = len(moving)
    moving_centre = np.einsum("ij->j", moving) / n
    m = moving - moving_centre  # the fit only needs the moving points about their centroid
    m_sum = np.einsum("ij->j", m)  # ~0, kept for exactness
    fixed_centre = np.einsum("ij->j", index.points) / max(len(index.points), 1)
    targets = index.points - fixed_centre
    closest = RigidNearest(index.tree, m, refresh=0.25)
    local = np.eye(4)  # transform of the centred moving points: current = R m + (R moving_centre + t)
    converged = False
    iterations = 0
    cross = t_sum = None
    for iterations in range(1, max_iterations + 1):  # noqa: B007 - the count is returned
        local[:3, :3] = transform[:3, :3]
        local[:3, 3] = transform[:3, :3] @ moving_centre + transform[:3, 3]
        rows, old = closest.update(local)
        if rows is None:  # every pair recomputed: sums from scratch (no drift)
            t = targets[closest.nearest]
            cross, t_sum = m.T @ t, np.einsum("ij->j", t)
        elif len(rows):
            dt = targets[closest.nearest[rows]] - targets[old]
            cross += m[rows].T @ dt
            t_sum += np.einsum("ij->j", dt)
        t_mean = t_sum / n
        rotation = transform[:3, :3]
        h = rotation @ (cross - np.outer(m_sum, t_mean))
        cs = local[:3, 3] + rotation @ (m_sum / n)
        step = rigid_fit_from_moments(h, cs, t_mean + fixed_centre)
        transform = step @ transform
        if np.linalg.norm(step[:3, 3]) < tolerance and rotation_angle_deg(step) < tolerance:
            converged = True
            break
    local[:3, :3] = transform[:3, :3]
    local[:3, 3] = transform[:3, :3] @ moving_centre + transform[:3, 3]
    closest.update(local)
    current = apply(local, m)
    delta = current - index.points[closest.nearest]
    distance2 = np.einsum("ij,ij->i", delta, delta)
    return IcpResult(transform, float(np.sqrt(np.mean(distance2))), iterations, converged)
