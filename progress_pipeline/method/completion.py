"""Step 6: percentage of completion by equation 4-1 — POC = A / A' x 100, capped at 100 and rounded — where A
and A' are plan (x-y) areas of the convex hulls of the largest 1.5 m cluster of each cloud's top slice
(appendix, area_convhll)."""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, Delaunay, QhullError

from .arrays import column_min


def top_slice(points: np.ndarray, thickness: float) -> np.ndarray:
    """Points within ``thickness`` below the highest point. (The appendix's strict ``z < max`` would drop a
    perfectly flat top entirely; the highest points are kept here.)"""
    if len(points) == 0:
        return points
    return points[points[:, 2] > points[:, 2].max() - thickness]


def plan_clusters(xy: np.ndarray, distance: float) -> np.ndarray:
    """Euclidean clustering in plan: labels such that points linked by chains of steps <= ``distance`` share one.

    Single-linkage clusters are the components of the Euclidean minimum spanning tree cut at ``distance``,
    and that tree is a subgraph of the Delaunay triangulation — so only Delaunay edges need testing.
    Points are first thinned to a grid of distance/20 (links move by at most 7 % of the distance).
    """
    n = len(xy)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    cell = distance / 20.0
    keys = np.floor((xy - column_min(xy)) / cell).astype(np.int64)
    keys = keys[:, 0] * (keys[:, 1].max() + 1) + keys[:, 1]
    _, representative, member_of = np.unique(keys, return_index=True, return_inverse=True)
    reps = xy[representative]
    m = len(reps)
    if m == 1:
        return np.zeros(n, dtype=np.int64)
    try:
        simplices = Delaunay(reps).simplices
        edges = np.concatenate([simplices[:, [0, 1]], simplices[:, [1, 2]], simplices[:, [2, 0]]])
    except QhullError:  # all collinear: neighbours along the line are the only candidates
        order = np.argsort(reps @ (reps[-1] - reps[0]))
        edges = np.stack([order[:-1], order[1:]], axis=1)
    short = np.linalg.norm(reps[edges[:, 0]] - reps[edges[:, 1]], axis=1) <= distance
    edges = edges[short]
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(m, m))
    _, rep_labels = connected_components(graph, directed=False)
    return rep_labels[member_of.ravel()]


def largest_cluster(points: np.ndarray, distance: float) -> np.ndarray:
    if len(points) == 0:
        return points
    labels = plan_clusters(points[:, :2], distance)
    return points[labels == np.bincount(labels).argmax()]


def plan_hull_area(points: np.ndarray) -> float:
    """Area of the plan convex hull; 0 for fewer than 3 points or a degenerate (collinear) set."""
    if len(points) < 3:
        return 0.0
    try:
        return float(ConvexHull(points[:, :2]).volume)  # in 2-D, "volume" is the area
    except QhullError:
        return 0.0


def top_face_area(points: np.ndarray, slice_thickness: float, cluster_distance: float) -> float:
    """The appendix's area_convhll: top slice -> largest cluster -> plan convex hull area."""
    return plan_hull_area(largest_cluster(top_slice(points, slice_thickness), cluster_distance))


def percentage_of_completion(built_area: float, design_area: float) -> float:
    """Equation 4-1 as coded in the appendix: min(100, round(A / A', 2) * 100), MATLAB rounding (half away)."""
    if design_area <= 0:
        return 0.0
    return float(min(100.0, np.floor(built_area / design_area * 100.0 + 0.5)))
