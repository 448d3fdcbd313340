"""Which element each as-built point belongs to, and how far it lies from the design.

Every as-built point takes the element of its nearest *registered* virtual point (the design's sampled
surfaces moved by the date's composite design -> scan transform), when that point is within the match
threshold (7 cm by default, the same distance the method segments with); otherwise it is labelled -1
(ground, formwork, equipment, vegetation, or work not in the design).

``distance`` is the distance to the nearest virtual point, a proxy for the distance to the design surface:
on a face sampled at spacing s it over-estimates the true point-to-surface distance by at most about
s / sqrt(2) (2 cm at the default 3 cm spacing) and is exact at the sample points. It is what the colour
maps and the ``distance_to_design`` dimension of the exported clouds show.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..method.transforms import apply
from ..model import VirtualCloud

UNLABELLED = -1


def registered_virtual(virtual: VirtualCloud, transform: np.ndarray) -> np.ndarray:
    """The virtual cloud in the scan frame (design -> scan 4x4 ``transform``)."""
    return apply(np.asarray(transform, dtype=np.float64), virtual.points)


def label_asbuilt(
    scan_points: np.ndarray, virtual: VirtualCloud, transform: np.ndarray, threshold: float
) -> tuple[np.ndarray, np.ndarray]:
    """(labels (N,) int32, -1 = not on any element; distance (N,) float64 metres to the nearest design point).

    ``scan_points`` are in the scan frame (metres relative to the scan origin, as ``AsBuiltCloud.points``);
    ``transform`` is the date's composite design -> scan transform (``Registration.transform``).
    """
    scan = np.asarray(scan_points, dtype=np.float64).reshape(-1, 3)
    if len(scan) == 0 or len(virtual.points) == 0:
        return np.full(len(scan), UNLABELLED, dtype=np.int32), np.full(len(scan), np.inf)
    # Sliding-midpoint splits (balanced_tree=False): the virtual cloud lies on planes, and median splits make
    # exact queries from points far off those planes (ground, machines) ~10x slower.
    tree = cKDTree(registered_virtual(virtual, transform), leafsize=32, balanced_tree=False, compact_nodes=False)
    distance, index = tree.query(scan, k=1, workers=-1)
    labels = np.where(distance <= threshold, np.asarray(virtual.labels, dtype=np.int32)[index], UNLABELLED)
    return labels.astype(np.int32, copy=False), np.asarray(distance, dtype=np.float64)


def label_counts(labels: np.ndarray, n_elements: int) -> np.ndarray:
    """Points per element index (length ``n_elements``); unlabelled points are not counted."""
    labels = np.asarray(labels)
    return np.bincount(labels[labels >= 0], minlength=n_elements)[:n_elements]
