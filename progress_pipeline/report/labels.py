"""Which element each as-built point belongs to, and how far it lies from the design.

Every as-built point takes the element of its nearest *registered* virtual point (the design's sampled
surfaces moved by the date's composite design -> scan transform), when that point is within the match
threshold (7 cm by default, the same distance the method segments with); otherwise it is labelled -1
(ground, formwork, equipment, vegetation, or work not in the design).

``distance`` is the distance to the nearest virtual point, a proxy for the distance to the design surface:
on a face sampled at spacing s it over-estimates the true point-to-surface distance by at most about
s / sqrt(2) (2 cm at the default 3 cm spacing) and is exact at the sample points. It is what the colour
maps and the ``distance_to_design`` dimension of the exported clouds show, measured up to ``REACH`` (1 m;
farther points are inf): the pictures grey everything beyond 0.5 m, and a bounded search is 5x faster than
an unbounded one on a site whose points are mostly ground metres from the design (measured: 1.9 against
9.6 s of CPU for 3.1 M points).
"""

from __future__ import annotations

import numpy as np

from ..method.coverage import design_nearest, design_tree
from ..method.transforms import apply
from ..model import VirtualCloud

UNLABELLED = -1
REACH = 1.0  # m: how far from the design distances are measured


def registered_virtual(virtual: VirtualCloud, transform: np.ndarray) -> np.ndarray:
    """The virtual cloud in the scan frame (design -> scan 4x4 ``transform``)."""
    return apply(np.asarray(transform, dtype=np.float64), virtual.points)


def label_asbuilt(
    scan_points: np.ndarray, virtual: VirtualCloud, transform: np.ndarray, threshold: float, reach: float = REACH
) -> tuple[np.ndarray, np.ndarray]:
    """(labels (N,) int32, -1 = not on any element; distance (N,) float64 metres to the nearest design point,
    inf beyond ``reach``).

    ``scan_points`` are in the scan frame (metres relative to the scan origin, as ``AsBuiltCloud.points``);
    ``transform`` is the date's composite design -> scan transform (``Registration.transform``). The points
    are taken to the design frame, so the virtual cloud's KD-tree (built once per cloud) serves every date.
    The points within ``threshold`` are the question the default method's segment step asks too
    (``coverage.design_nearest``, answered once per process); only the others are searched out to ``reach``
    (a nearest point within ``threshold`` is the nearest within any larger bound).
    """
    scan = np.asarray(scan_points, dtype=np.float64).reshape(-1, 3)
    if len(scan) == 0 or len(virtual.points) == 0:
        return np.full(len(scan), UNLABELLED, dtype=np.int32), np.full(len(scan), np.inf)
    in_design = apply(np.linalg.inv(np.asarray(transform, dtype=np.float64)), scan)
    near_distance, index = design_nearest(virtual, in_design, threshold)
    distance, index = np.array(near_distance, dtype=np.float64), np.array(index)
    farther = np.flatnonzero(~np.isfinite(distance))
    if reach > threshold and len(farther):
        distance[farther], index[farther] = design_tree(virtual).query(
            in_design[farther], k=1, distance_upper_bound=reach
        )
    near = distance <= threshold  # the bounded query's bound is strict: a point at exactly ``threshold`` too
    labels = np.full(len(scan), UNLABELLED, dtype=np.int32)
    labels[near] = np.asarray(virtual.labels, dtype=np.int32)[index[near]]
    return labels, distance


def label_counts(labels: np.ndarray, n_elements: int) -> np.ndarray:
    """Points per element index (length ``n_elements``); unlabelled points are not counted."""
    labels = np.asarray(labels)
    return np.bincount(labels[labels >= 0], minlength=n_elements)[:n_elements]
