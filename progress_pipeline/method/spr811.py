"""The report's method for one scan date (SPR 811, Figures 4.4 and 4.5), step by step:

register  match the coarse-aligned virtual cloud to the scan within 7 cm, point-to-point ICP  (steps 3-4)
segment   each element's registered top slice matched to the subsampled virtual cloud     (step 5)
measure   equation 4-1 on the largest cluster of each top slice                             (step 6)
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config import ProjectConfig
from ..model import ElementResult, Segments, VirtualCloud
from . import local_search
from .coarse import CoarseRegistration
from .completion import percentage_of_completion, top_face_area
from .matching import NeighbourIndex
from .registration import Registration, check_registration, register_point_to_point
from .segmentation import element_fragment
from .transforms import apply


def register(
    virtual: VirtualCloud, scan: np.ndarray, coarse: CoarseRegistration, config: ProjectConfig, where: str
) -> Registration:
    """The report's steps 3-4 (match within 7 cm, point-to-point ICP), after a pre-alignment the report does
    not have: its pairs reach 7 cm, so a date whose georeference drifted farther than that from the coarse
    pose could never be matched. The local search (``local_search.register``, shared with the default method) moves the
    start to its best pose when that lies more than half the match distance from the coarse pose; the ICP
    and everything after it are the report's. The gate then judges the ICP's pose against the search's (no
    second opinion from the coarse pose: from there the report's 7 cm pairs cannot move the pose, so it is no
    competing estimate, and that ICP took up to 285 s on a 0.5 M-point date 25 cm off). For the same reason its
    pose from an unmoved start is never taken unchecked (``fine_travels=False``): it must agree with the
    search's within ``gate.max_gap``."""
    t, r = config.thresholds, config.registration
    if not config.basin.enabled:
        registration = register_point_to_point(
            virtual.points, scan, coarse, t.match, r.icp_tolerance, r.icp_max_iterations
        )
        return check_registration(registration, t.min_matches, t.max_rmse, where)
    coarse_start = np.linalg.inv(coarse.transform)

    def icp_from(start: np.ndarray, give_up: bool) -> Registration:
        """The report's ICP from ``start`` (scan -> design), the transform split as coarse then the rest."""
        fit = register_point_to_point(
            virtual.points,
            scan,
            dataclasses.replace(coarse, transform=np.linalg.inv(start)),
            t.match,
            r.icp_tolerance,
            r.icp_max_iterations,
        )
        return dataclasses.replace(fit, coarse=coarse.transform, fine=fit.transform @ coarse_start)

    registration = local_search.register(
        virtual,
        scan,
        coarse.transform,
        config.basin,
        config.gate,
        where,
        icp_from,
        t.match / 2,
        False,
        fine_travels=False,
    )
    return check_registration(registration, t.min_matches, t.max_rmse, where)


def segment(
    virtual: VirtualCloud, registration: Registration, config: ProjectConfig, scan: np.ndarray | None = None
) -> Segments:
    """(The report segments the subsampled *virtual* cloud; ``scan`` is not needed.)"""
    t = config.thresholds
    subsampled = NeighbourIndex(apply(registration.transform, virtual.points[registration.matched_virtual]))
    fragments, labels = [], []
    for index in range(len(virtual.names)):
        fragment = element_fragment(
            apply(registration.transform, virtual.element(index)), subsampled, t.match, t.top_slice
        )
        fragments.append(fragment)
        labels.append(np.full(len(fragment), index, dtype=np.int32))
    return Segments(points=np.concatenate(fragments), labels=np.concatenate(labels))


def measure(
    virtual: VirtualCloud, registration: Registration, segments: Segments, config: ProjectConfig
) -> list[ElementResult]:
    t = config.thresholds
    results = []
    for index, name in enumerate(virtual.names):
        fragment = segments.element(index)
        design_area = top_face_area(apply(registration.transform, virtual.element(index)), t.top_slice, t.cluster)
        if len(fragment) == 0:
            results.append(ElementResult(name, False, None, 0.0, design_area, 0))
            continue
        built_area = top_face_area(fragment, t.top_slice, t.cluster)
        poc = percentage_of_completion(built_area, design_area)
        results.append(ElementResult(name, True, poc, built_area, design_area, len(fragment)))
    return results


class Spr811Method:
    """The report's method (this module), configured by the project's ``thresholds`` and ``registration``."""

    name = "spr811"

    def __init__(self, config: ProjectConfig):
        self.config = config

    def register(self, virtual: VirtualCloud, scan: np.ndarray, coarse: CoarseRegistration, where: str) -> Registration:
        return register(virtual, scan, coarse, self.config, where)

    def segment(self, virtual: VirtualCloud, registration: Registration, scan: np.ndarray) -> Segments:
        return segment(virtual, registration, self.config)

    def measure(self, virtual, registration, segments, scan, meshes) -> list[ElementResult]:
        return measure(virtual, registration, segments, self.config)
