"""Step 5: segmentation and recognition (report 4.1.2.2). An element's registered virtual points in its top
slice are matched to the registered subsampled virtual cloud; the matched points, denoised, are the
element's *fragment* — its as-built state. No match: the element is not detected (not built, or occluded)."""

from __future__ import annotations

import numpy as np

from .completion import top_slice
from .denoise import statistical_outlier_removal
from .matching import NeighbourIndex


def element_fragment(
    element_points: np.ndarray, subsampled: NeighbourIndex, match_threshold: float, slice_thickness: float
) -> np.ndarray:
    """The fragment of the subsampled virtual cloud that stands for this element's as-built state."""
    query = top_slice(element_points, slice_thickness)
    matches = subsampled.nearest_within(query, match_threshold)
    if len(matches) == 0:
        return np.zeros((0, 3))
    # As the appendix: the nearest subsampled point of every matched query point (repeats kept).
    return statistical_outlier_removal(subsampled.points[matches.target_index])
