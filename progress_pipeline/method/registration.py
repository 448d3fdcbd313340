"""Steps 2-4 together: crop the scan to the design's neighbourhood, match, fine-register, check the result.

The result of a date's registration is what every later step needs: the composite (coarse then fine)
transform and the subsampled virtual cloud (as indices into the virtual cloud)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import RegistrationError
from .arrays import column_max, column_min
from .coarse import CoarseRegistration
from .icp import point_to_point_icp
from .matching import NeighbourIndex
from .transforms import apply


@dataclass(frozen=True)
class Registration:
    coarse: np.ndarray  # 4x4 design -> scan from control points (identity when coarse = none)
    fine: np.ndarray  # 4x4 correction found by ICP, applied after the coarse transform
    rmse: float  # metres, fine-registration RMSE over the matched pairs
    points_in: int  # as-built points of the date (after cropping)
    points_matched: int  # pairs after nearest-neighbour matching (size of each subsampled cloud)
    iterations: int
    converged: bool
    matched_virtual: np.ndarray  # indices into the virtual cloud: the subsampled virtual cloud
    figures: dict = field(default_factory=dict)  # the gate's evidence (``local_search.judge``): gate_* columns

    @property
    def transform(self) -> np.ndarray:
        """Composite design -> scan transform (coarse, then fine)."""
        return self.fine @ self.coarse


def crop_box(design_in_scan_frame: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The design's bounding box grown by ``margin``: (low, high)."""
    return column_min(design_in_scan_frame) - margin, column_max(design_in_scan_frame) + margin


def check_registration(registration: Registration, min_matches: int, max_rmse: float, where: str) -> Registration:
    """Fail the date loudly instead of producing a POC from a bad alignment."""
    if registration.points_matched < min_matches:
        raise RegistrationError(
            where,
            f"only {registration.points_matched} virtual points have an as-built point within the match threshold "
            f"(need {min_matches}); is this scan of this site, and are the control points right?",
        )
    if not np.isfinite(registration.rmse) or registration.rmse > max_rmse:
        raise RegistrationError(
            where,
            f"fine registration RMSE {registration.rmse:.3f} m exceeds {max_rmse:.3f} m; alignment is not trustworthy",
        )
    return registration


def register_point_to_point(
    virtual_points: np.ndarray,
    scan: np.ndarray,
    coarse: CoarseRegistration,
    match_threshold: float,
    tolerance: float,
    max_iterations: int,
) -> Registration:
    """The report's fine registration (Fig. 4.4): match every coarse-aligned virtual point to its nearest as-built
    point within the threshold, giving two subsampled clouds of equal size; point-to-point ICP between them."""
    moved = apply(coarse.transform, virtual_points)
    matches = NeighbourIndex(scan).nearest_within(moved, match_threshold)
    if len(matches) < 3:
        return Registration(
            coarse.transform, np.eye(4), float("inf"), len(scan), len(matches), 0, False, matches.query_index
        )
    subsampled_virtual = moved[matches.query_index]
    # The subsampled as-built cloud, scan[matches.target_index], repeats a scan point for every virtual point
    # matched to it; its closest points are those of its distinct points (same coordinates), a smaller tree.
    subsampled_asbuilt = scan[np.unique(matches.target_index)]
    icp = point_to_point_icp(subsampled_virtual, subsampled_asbuilt, tolerance, max_iterations)
    return Registration(
        coarse=coarse.transform,
        fine=icp.transform,
        rmse=icp.rmse,
        points_in=len(scan),
        points_matched=len(matches),
        iterations=icp.iterations,
        converged=icp.converged,
        matched_virtual=matches.query_index,
    )
