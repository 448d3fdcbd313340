"""Step 4: fine registration by point-to-point ICP (Besl & McKay), as MATLAB's pcregistericp in the report:
all closest-point pairs are used, and iterations stop when the change of the transform between two
iterations falls below the tolerance (1e-6 in translation, metres, and rotation, degrees).

The closest-point queries are the cost (one per moving point and iteration, unbounded as the algorithm
wants): they run on pykdtree in the Morton order of the moving cloud (computed once: ICP moves it by
centimetres), ~2.3x faster than cKDTree in scan order; the fixed cloud is queried without its duplicates
(the report's subsampled as-built cloud repeats a scan point for every virtual point matched to it), which
changes no closest point's coordinates."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .matching import NeighbourIndex
from .neighbours import morton_order
from .transforms import apply, rigid_fit, rotation_angle_deg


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
    index = fixed if isinstance(fixed, NeighbourIndex) else NeighbourIndex(fixed)
    transform = np.eye(4) if initial is None else initial.copy()
    order = morton_order(apply(transform, moving))
    converged = False
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        current = apply(transform, moving)
        _, nearest = index.tree.query_in_order(current, order)
        step = rigid_fit(current, index.points[nearest])
        transform = step @ transform
        if np.linalg.norm(step[:3, 3]) < tolerance and rotation_angle_deg(step) < tolerance:
            converged = True
            break
    distance, _ = index.tree.query_in_order(apply(transform, moving), order)
    return IcpResult(transform, float(np.sqrt(np.mean(distance**2))), iterations, converged)
