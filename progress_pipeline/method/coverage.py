"""The default method: design-surface coverage. For one scan date:

    register  robust point-to-plane ICP of the scan onto the design surfaces (after the coarse transform),
              trimmed of patches off their faces; started where the walls seen on both faces put the scan
    segment   scan points that support a design surface: within the match distance, with a normal that
              agrees with the face's; per element
    measure   per design-surface cell (0.25 m): covered when supported on average on the face (not a
              formwork skin a few cm off, not fill meeting it at an angle); observed when the scanner could
              have seen it; POC = covered / observed area of the faces that carry the element's progress
              (top faces for slabs, side faces for walls, so lifts of a wall show); downward faces never
              count (when built they sit on the ground, and what supports them is fill or formwork)

It fixes the report's known limits: no convex hull (L-shaped and gappy pours get their true share), no
largest-cluster step (sparse parts count), vertical progress is measured, and an element the scanner could
not see is *occluded* (keeps its last value) instead of *not built*; one standing in forms with nothing of
it showing is *in forms* (what is inside cannot be seen: unknown that date).
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..config import CoverageConfig, ProjectConfig, ScannerModel
from ..errors import RegistrationError
from ..model import (
    COMPLETE,
    COMPLETE_AT,
    IN_FORMS,
    IN_PROGRESS,
    NOT_STARTED,
    OCCLUDED,
    ElementResult,
    Segments,
    VirtualCloud,
)
from . import local_search
from .arrays import column_max, column_min
from .coarse import CoarseRegistration
from .neighbours import MORTON_MIN, Tree, morton_order, radius_index
from .point_to_plane import estimate_normals, plane_residual, point_to_plane_icp
from .registration import Registration, check_registration
from .sampling import voxel_downsample
from .transforms import apply, box_corners, from_rotation_translation
from .visibility import estimate_trajectory, mesh_self_occlusion, observation_weight

UP, SIDE, DOWN = 0, 1, 2  # face orientations of a design cell


@dataclass(frozen=True)
class SurfaceCells:
    """Design surfaces cut into cells: each virtual point belongs to one cell of one face orientation."""

    of_point: np.ndarray  # (N,) cell index of each virtual point
    centre: np.ndarray  # (C, 3)
    normal: np.ndarray  # (C, 3) unit
    area: np.ndarray  # (C,) m²
    element: np.ndarray  # (C,) element label
    face: np.ndarray  # (C,) UP / SIDE / DOWN
    patch: np.ndarray  # (C,) index of the coarser patch (cfg.patch m) whose mean offset judges the cell
    bearing: np.ndarray  # (C,) element resting on this upward face (deck on an abutment seat), -1 for none


def _cell_keys(virtual: VirtualCloud, size: float, subset: np.ndarray | None = None) -> np.ndarray:
    """One int64 key per (element, face orientation, voxel of ``size``) of each virtual point (of ``subset``
    only, when given: the same keys, the grid still anchored on the whole cloud)."""
    lo, hi = column_min(virtual.points), column_max(virtual.points)
    points, normals, labels = virtual.points, virtual.normals, virtual.labels
    if subset is not None:
        points, normals, labels = points[subset], normals[subset], labels[subset]
    face_key = np.round(normals * 2).astype(np.int64) + 2  # separates opposite and differently oriented faces
    voxel = np.floor((points - lo) / size).astype(np.int64)
    dims = np.floor((hi - lo) / size).astype(np.int64) + 1
    key = (labels.astype(np.int64) * 125 + (face_key[:, 0] * 25 + face_key[:, 1] * 5 + face_key[:, 2])) * dims[
        0
    ] + voxel[:, 0]
    return (key * dims[1] + voxel[:, 1]) * dims[2] + voxel[:, 2]


def _centre_and_normal(
    group: np.ndarray, points: np.ndarray, normals: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per group (``group``: 0..G-1 per point): point count, centroid and unit mean normal."""
    n = group.max() + 1
    count = np.bincount(group, minlength=n).astype(float)
    centre = np.stack([np.bincount(group, points[:, k], minlength=n) for k in range(3)], axis=1) / count[:, None]
    normal = np.stack([np.bincount(group, normals[:, k], minlength=n) for k in range(3)], axis=1)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    return count, centre, normal


def surface_cells(virtual: VirtualCloud, spacing: float, cfg: CoverageConfig) -> SurfaceCells:
    _, first, of_point = np.unique(_cell_keys(virtual, cfg.cell), return_index=True, return_inverse=True)
    of_point = of_point.ravel()
    count, centre, normal = _centre_and_normal(of_point, virtual.points, virtual.normals)
    face = np.where(normal[:, 2] > 0.7, UP, np.where(normal[:, 2] < -0.7, DOWN, SIDE))
    _, patch = np.unique(_cell_keys(virtual, cfg.patch, first), return_inverse=True)
    element = virtual.labels[first]
    # Bearing cells: an upward face with another element's surface right on it.
    tree = radius_index(virtual.points, sliding_midpoint=True)
    up = np.flatnonzero(face == UP)
    nearby = tree.query_ball_point(centre[up] + [0, 0, 0.01], r=cfg.bearing_gap, workers=-1)
    bearing = np.full(len(face), -1, dtype=np.int64)
    for i, hits in zip(up, nearby):  # one list per upward cell, not per point
        others = virtual.labels[hits][virtual.labels[hits] != element[i]] if hits else []
        if len(others):
            bearing[i] = np.bincount(others).argmax()
    return SurfaceCells(of_point, centre, normal, count * spacing**2, element, face, patch.ravel(), bearing)


def design_tree(virtual: VirtualCloud) -> Tree:
    """The KD-tree over the whole virtual cloud (built once per cloud, reused by every date it meets)."""
    return virtual.derived("tree", lambda: Tree(virtual.points))


NEAREST_KEPT = 3  # answers of ``design_nearest`` kept per cloud (a date's scan, its segments, one spare)


def points_digest(points: np.ndarray) -> str:
    """sha256 of a cloud's bytes (60 ms for 3 M points): what the answers kept with the cloud are keyed by."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    return hashlib.sha256(points.data).hexdigest() if points.size else ""


def _kept(virtual: VirtualCloud, name: str, key: tuple, build):
    """``build()`` (arrays, made read-only: every caller asking the same question shares them) kept with the
    cloud under ``name``, the last ``NEAREST_KEPT`` keys."""
    memo = virtual.derived(name, OrderedDict)
    if key not in memo:
        value = build()
        for array in value if isinstance(value, tuple) else (value,):
            array.flags.writeable = False
        memo[key] = value
        while len(memo) > NEAREST_KEPT:
            memo.popitem(last=False)
    memo.move_to_end(key)
    return memo[key]


def _nearest_key(bound: float, points: np.ndarray, digest: str) -> tuple:
    """What ``design_nearest``'s answers are kept under: the bound, the points' shape and bytes."""
    return float(bound), points.shape, digest


def scan_order(virtual: VirtualCloud, points: np.ndarray, digest: str | None = None) -> np.ndarray:
    """``morton_order`` of ``points`` (a date's scan in the design frame), kept with the cloud like the nearest
    answers: the labelled cloud's query and segment's both visit the scan in it (0.45 s for 3 M points).
    ``digest``: ``points_digest(points)``, when the caller has it."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    key = (points.shape, digest or points_digest(points))
    return _kept(virtual, "morton", key, lambda: morton_order(points))


def design_nearest(
    virtual: VirtualCloud,
    points: np.ndarray,
    bound: float,
    order: np.ndarray | None = None,
    digest: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(distance, index) of the nearest design point of each of ``points`` (design frame) within ``bound``,
    as ``Tree.query`` answers it (read-only arrays). The last answers are kept with the cloud, keyed by the
    bound and the points' exact bytes (``points_digest``): the steps of one process that ask the same question
    (a date's segment, its labelled cloud, its measure) pay one query (1-2 s at 6 M points). A nearest
    neighbour depends on its query point alone, so a kept answer is the one a new query would give.
    ``order``: the points' Morton order, when the caller has it (else, for as many points as ``Tree.query``
    sorts, ``scan_order``'s); ``digest``: ``points_digest(points)``, when the caller has it."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    digest = digest or points_digest(points)

    def query():
        tree, by = design_tree(virtual), order
        if by is None and len(points) >= MORTON_MIN:
            by = scan_order(virtual, points, digest)
        return tree.query(points, 1, bound) if by is None else tree.query_in_order(points, by, 1, bound)

    return _kept(virtual, "nearest", _nearest_key(bound, points, digest), query)


def cells_of(virtual: VirtualCloud, spacing: float, cfg: CoverageConfig) -> SurfaceCells:
    """``surface_cells`` of the cloud, built once per cloud, spacing and configuration."""
    return virtual.derived(("cells", spacing, cfg), lambda: surface_cells(virtual, spacing, cfg))


def opposite_patches(
    points: np.ndarray, normals: np.ndarray, labels: np.ndarray, patch_of: np.ndarray, cfg: CoverageConfig
) -> tuple[np.ndarray, np.ndarray]:
    """For each patch, the patch of the same element on the other face of the wall behind it (normals
    opposed, straight across within cfg.patch, at most cfg.wall_thickness back), or -1; and each patch's normal."""
    _, centre, normal = _centre_and_normal(patch_of, points, normals)
    element = labels[np.unique(patch_of, return_index=True)[1]]
    pairs = radius_index(centre).query_pairs(cfg.wall_thickness + cfg.patch, output_type="ndarray")
    a, b = pairs[:, 0], pairs[:, 1]
    gap = centre[b] - centre[a]
    across = np.einsum("ij,ij->i", gap, normal[a])
    lateral = np.linalg.norm(gap - across[:, None] * normal[a], axis=1)
    # b behind a's face (and so a behind b's): opposed normals, same element
    ok = (element[a] == element[b]) & (np.einsum("ij,ij->i", normal[a], normal[b]) < -0.9)
    ok &= (across < 0) & (-across <= cfg.wall_thickness) & (lateral < cfg.patch / 2)
    a, b, lateral = a[ok], b[ok], lateral[ok]
    opposite = np.full(len(centre), -1, dtype=np.int64)
    order = np.argsort(-lateral)  # the straightest-across pair written last wins
    opposite[a[order]] = b[order]
    opposite[b[order]] = a[order]
    return opposite, normal


def _registration_design(
    virtual: VirtualCloud, cfg: CoverageConfig
) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray], Tree]:
    """The thinned design points the registration fits to (indices), the patch of each, (the opposite patch,
    the normal) of each patch (``opposite_patches``) and their KD-tree (built once per cloud)."""

    def build():
        # The grid starts off the design's corner (``design_registration_grid_phase``): faces are sampled on a
        # lattice from their vertices, and a grid from the corner puts its boundaries on lattice points, which
        # fall in or out with the last bits of the vertices (one model as STL and as IFC: 1.3 mm apart on 06-22).
        design = voxel_downsample(virtual.points, cfg.design_registration_voxel, cfg.design_registration_grid_phase)
        design = design[
            virtual.normals[design, 2] > -0.7
        ]  # bottoms touch the ground: they attract terrain, not concrete
        patch_of = np.unique(_cell_keys(virtual, cfg.patch, design), return_inverse=True)[1].ravel()
        opposite, patch_normal = opposite_patches(
            virtual.points[design], virtual.normals[design], virtual.labels[design], patch_of, cfg
        )
        return design, patch_of, (opposite, patch_normal), Tree(virtual.points[design])

    return virtual.derived(("registration-design", cfg), build)


def _paired(count: np.ndarray, opposite: np.ndarray, min_points: int) -> np.ndarray:
    """Patches whose wall is seen on both faces (each with ``min_points`` of support)."""
    return (opposite >= 0) & (count >= min_points) & (count[opposite] >= min_points)


def wall_shift(
    mean: np.ndarray, count: np.ndarray, opposite: np.ndarray, normal: np.ndarray, cfg: CoverageConfig
) -> np.ndarray:
    """Where a scan sits off the design, told by walls seen on both faces: half the difference of the two
    faces' mean offsets is the shift along the wall's normal, whatever stands proud of both (forms, a skin of
    noise). Least squares over the walls (Huber-weighted), in the directions they span; 0 along the others.
    ``mean``, ``count``: per patch at the current pose."""
    a = np.flatnonzero(_paired(count, opposite, cfg.trim_pair_points))
    if len(a) < 3:
        return np.zeros(3)
    n = normal[a]
    along = (mean[a] - mean[opposite[a]]) / 2
    base = np.minimum(count[a], count[opposite[a]]).astype(float)
    shift = np.zeros(3)
    for _ in range(5):
        residual = along - n @ shift
        w = base * np.minimum(1.0, cfg.wall_shift_huber / np.maximum(np.abs(residual), 1e-12))
        h = (n * w[:, None]).T @ n
        values, vectors = np.linalg.eigh(h)
        spanned = values > cfg.wall_shift_span * values[-1]
        g = vectors.T @ ((n * w[:, None]).T @ along)
        shift = vectors[:, spanned] @ (g[spanned] / values[spanned])
    return shift


def walls_consistent(mean: np.ndarray, count: np.ndarray, opposite: np.ndarray, normal: np.ndarray, shift, cfg) -> bool:
    """Whether the walls' reading ``shift`` is one many walls share: at least ``cfg.wall_settle_pairs`` patches
    seen on both faces, and a ``cfg.wall_settle_agreement`` share of them within ``cfg.wall_shift_huber`` of it.
    A few pairs, or pairs that disagree (a slab's top against its falsework-hidden bottom, a wall with fill on
    one face), are not evidence enough to move a fit (demo: 07-13, abutments in forms on both faces, 99 pairs,
    94 % agreeing; every other date 2-39 pairs, 38-62 % agreeing where more than 13)."""
    a = np.flatnonzero(_paired(count, opposite, cfg.trim_pair_points))
    if len(a) < cfg.wall_settle_pairs:
        return False
    along = (mean[a] - mean[opposite[a]]) / 2
    return float(np.mean(np.abs(along - normal[a] @ shift) < cfg.wall_shift_huber)) >= cfg.wall_settle_agreement


FIT_NORMAL_AGREEMENT = 0.9  # |cos| of scan and face normals the fine fit pairs (and its figures are taken at)


def settle_by_walls(
    to_design: np.ndarray, patch_offsets, opposite: np.ndarray, normal: np.ndarray, cfg: CoverageConfig
):
    """A fit the walls seen on both faces consistently place more than ``cfg.wall_agreement`` off slid along a
    direction only formwork pins (demo 07-13: along the bridge the abutments' forms are nearly all the scan shows,
    and a refit slides back onto one face of each): move it where the walls say, in the directions they span,
    without refitting (at most ``cfg.wall_settle_passes`` times, until they agree within ``cfg.wall_settle_done``).
    Any other fit is returned unchanged. ``patch_offsets(transform)``: (mean, count) per patch at that pose."""
    mean, count = patch_offsets(to_design)
    shift = wall_shift(mean, count, opposite, normal, cfg)
    if np.linalg.norm(shift) <= cfg.wall_agreement or not walls_consistent(mean, count, opposite, normal, shift, cfg):
        return to_design
    for _ in range(cfg.wall_settle_passes):
        to_design = from_rotation_translation(np.eye(3), -shift) @ to_design
        if np.linalg.norm(shift) < cfg.wall_settle_done:
            break
        shift = wall_shift(*patch_offsets(to_design), opposite, normal, cfg)
    return to_design


def register(
    virtual: VirtualCloud, scan: np.ndarray, coarse: CoarseRegistration, config: ProjectConfig, where: str
) -> Registration:
    """The basin, the fine step, the gate (``local_search.register``, as for spr811): the fine step
    (``fine_fit``) starts from the search's best when the coarse pose is farther off than it recovers by itself
    (``basin.keep_start``), and then from the coarse pose too; of two fits that land apart, the one explaining
    clearly more of the scan (``gate.min_lead``) is taken, else the date is refused (``local_search.judge``)."""
    t = config.thresholds
    if not config.basin.enabled:
        return check_registration(fine_fit(virtual, scan, coarse, config, where), t.min_matches, t.max_rmse, where)

    def fit(start: np.ndarray, give_up: bool) -> Registration | None:
        return fine_fit(virtual, scan, coarse, config, where, start=start, give_up=give_up)

    basin = config.basin
    registration = local_search.register(
        virtual,
        scan,
        coarse.transform,
        basin,
        config.gate,
        where,
        fit,
        basin.keep_start,
        second_opinion=True,
        starts_off=basin.starts_off,
    )
    return check_registration(registration, t.min_matches, t.max_rmse, where)


def fine_fit(
    virtual: VirtualCloud,
    scan: np.ndarray,
    coarse: CoarseRegistration,
    config: ProjectConfig,
    where: str,
    limit_reach: bool = True,
    start: np.ndarray | None = None,
    give_up: bool = False,
) -> Registration | None:
    """Robust point-to-plane ICP of the scan onto the design, trimmed by patches: formwork skins 3-5 cm proud
    of a face, or fill and gravel a few cm under a slab top, pull a plain robust ICP by centimetres and tenths
    of a degree (measured on the demo). After each round, design patches whose support sits off the face on
    average are dropped and the scan registered again onto the rest: the built concrete is the largest
    self-consistent part of the design. Which patches are off is judged at the start, so the start is first
    moved to where the walls seen on both faces put the scan (``wall_shift``: forms stand proud of both faces
    alike), and the judgement is made again from the fit until it settles. ``start``: scan -> design, where
    the fit starts (default: the coarse pose). Unchecked: ``register`` judges it."""
    cfg = config.coverage
    reach = cfg.registration_reach if limit_reach else None
    design, patch_of, (opposite, patch_normal), thinned_tree = _registration_design(virtual, cfg)
    thin = scan[voxel_downsample(scan, cfg.registration_voxel, cfg.registration_grid_phase, in_frame=True)]
    normals, planarity = estimate_normals(thin)
    planar = planarity > cfg.min_planarity
    moving, moving_normals = thin[planar], normals[planar]
    to_design = np.linalg.inv(coarse.transform) if start is None else start  # scan -> design
    # Only scan points that can ever fall within the widest correspondence distance take part (about half:
    # the rest is terrain and clutter metres from the design). Exact as long as no point moves farther than
    # ``reach`` - widest distance during registration, checked below (the fine correction is cm); else the
    # registration is redone with every point (``limit_reach=False``).
    start, all_moving = to_design, moving
    if reach is not None:
        at_start = apply(start, all_moving)
        reachable = np.isfinite(thinned_tree.query(at_start, k=1, distance_upper_bound=reach)[0])
        moving, moving_normals = moving[reachable], moving_normals[reachable]

    last_offsets = {}  # the latest pose's reading: the walls' check and the settling ask for the same pose

    def patch_offsets(transform):
        """Mean signed offset and support count of every design patch under ``transform``."""
        key = transform.tobytes()
        if key not in last_offsets:
            last_offsets.clear()
            last_offsets[key] = _patch_offsets(transform)
        return last_offsets[key]

    def _patch_offsets(transform):
        current = apply(transform, moving)
        d, j = thinned_tree.query(current, k=1, distance_upper_bound=cfg.registration_stages[0])
        near = np.isfinite(d)
        jj = j[near]
        offset = np.einsum("ij,ij->i", current[near] - virtual.points[design[jj]], virtual.normals[design[jj]])
        n_patch = patch_of.max() + 1
        count = np.bincount(patch_of[jj], minlength=n_patch)
        return np.bincount(patch_of[jj], offset, minlength=n_patch) / np.maximum(count, 1), count

    def trimmed_fit(to_design):
        """Trim before the first ICP: at a start a few cm off, a form skin or gravel already sits 3-7 cm off
        its face, concrete within the start's error; once ICP has slid onto the forms it is too late."""
        mean, count = patch_offsets(to_design)
        usable = ~((count >= cfg.trim_min_points) & (np.abs(mean) > cfg.trim_initial))[patch_of]
        # A wall in forms scans thicker than designed on both faces; the sum of the two faces' offsets does
        # not depend on where the start is (a shift moves one face out as far as the other in).
        thicker = _paired(count, opposite, cfg.trim_pair_points) & ((mean + mean[opposite]) / 2 > cfg.trim_thicker)
        usable &= ~thicker[patch_of]
        result, kept, kept_tree = None, None, None
        for _ in range(cfg.trim_rounds):
            kept = design[usable]
            kept_tree = Tree(virtual.points[kept])
            result = point_to_plane_icp(
                moving,
                moving_normals,
                kept_tree,
                virtual.points[kept],
                virtual.normals[kept],
                initial=to_design,
                stages=cfg.registration_stages,
                min_normal_agreement=FIT_NORMAL_AGREEMENT,
                fixed_patches=patch_of[usable],
                patch_kernels=cfg.patch_kernels,
            )
            if not np.isfinite(result.rmse):
                raise RegistrationError(where, "no scan surface lies near the design after coarse registration")
            to_design = result.transform
            if reach is not None:
                moved = np.max(np.linalg.norm(apply(to_design, all_moving) - at_start, axis=1))
                if moved > reach - cfg.registration_stages[0]:
                    return None
            mean, count = patch_offsets(to_design)
            new_usable = usable & ~((count >= cfg.trim_min_points) & (np.abs(mean) > cfg.trim_offset))[patch_of]
            if np.array_equal(new_usable, usable):
                break
            usable = new_usable
        return result, kept, kept_tree

    corners = box_corners(virtual.points[design])

    def settled_fit(to_design):
        """The first trim is only as good as the start it is judged at (control points or the automatic
        search leave 3-7 cm): while the fit moved farther than cfg.trim_settled from its start, judge it again
        from the fit."""
        for _ in range(cfg.trim_passes):
            fitted = trimmed_fit(to_design)
            if fitted is None:
                return None
            result = fitted[0]
            moved = np.linalg.norm(apply(result.transform, corners) - apply(to_design, corners), axis=1).max()
            to_design = result.transform
            if moved < cfg.trim_settled:
                break
        return fitted

    def walls_disagree(fit):
        """How far the walls seen on both faces say a fit still sits off the design (m); inf for no fit."""
        return (
            np.inf
            if fit is None
            else float(np.linalg.norm(wall_shift(*patch_offsets(fit[0].transform), opposite, patch_normal, cfg)))
        )

    def pairs_too_few(fit):
        """A fit that pairs a small share of the scan near the design collapsed onto a corner of it."""
        return fit[0].inliers < cfg.fit_min_share * len(moving)

    def better(a, b):
        """Of two fits: one that exists, then one that did not collapse, then the one the walls agree with."""
        if a is None or b is None:
            return b if a is None else a
        if pairs_too_few(a) != pairs_too_few(b):
            return b if pairs_too_few(a) else a
        return b if walls_disagree(b) < walls_disagree(a) else a

    # Walls seen on both faces tell where the scan sits whatever stands proud of them: start from there. A fit
    # they still disagree with slid along a direction little concrete pins (forms and gravel pulling
    # together); one that slid beyond its reach or collapsed onto a few patches started from a wrong reading
    # (demo 08-22 at some phases of the thinning grid: the walls read 12 cm in z, the fit paired 2.3 % of the
    # scan and landed 0.5 m off). Then the fit from the start as given is tried too, and the better kept.
    walls_say = wall_shift(*patch_offsets(to_design), opposite, patch_normal, cfg)
    shifted = from_rotation_translation(np.eye(3), -walls_say) @ to_design
    result = settled_fit(shifted)
    if result is None or pairs_too_few(result) or walls_disagree(result) > cfg.wall_agreement:
        result = better(result, settled_fit(to_design))
    if result is None:  # moved farther than the reach: again with every point (``give_up``: None instead)
        return None if give_up else fine_fit(virtual, scan, coarse, config, where, limit_reach=False, start=start)
    result, kept, kept_tree = result
    settled = settle_by_walls(result.transform, patch_offsets, opposite, patch_normal, cfg)
    rmse, matched = result.rmse, result.inliers
    if not np.array_equal(settled, result.transform):  # moved without refitting: the fit's figures at the new pose
        rmse, matched = plane_residual(
            moving,
            moving_normals,
            kept_tree,
            kept_tree.points,
            virtual.normals[kept],
            settled,
            cfg.registration_stages[-1],
            min_normal_agreement=FIT_NORMAL_AGREEMENT,
        )
    design_to_scan = np.linalg.inv(settled)
    registration = Registration(
        coarse=coarse.transform,
        fine=design_to_scan @ np.linalg.inv(coarse.transform),
        rmse=rmse,
        points_in=len(scan),
        points_matched=matched,
        iterations=result.iterations,
        converged=result.converged,
        matched_virtual=np.zeros(0, dtype=np.int64),
    )
    return registration


def support(
    virtual: VirtualCloud,
    scan_in_design: np.ndarray,
    threshold: float,
    spacing: float,
    cfg: CoverageConfig,
    digest: str | None = None,
):
    """Scan points that support a design surface: (scan index, design point index, signed offset).

    A supporting point lies within ``threshold`` of the face along its normal, over the face (its nearest
    design point is no farther along the face than the sampling allows, so fill or road meeting the edge of
    a narrow top does not count), and its local surface normal agrees with the face's.

    The scan's local normals (12 nearest scan points) are the cost; they are computed only for the points
    that pass the cheap tests first (near a face, over it), and every query runs on the scan sorted in
    Morton order once (cache-friendly). ``digest``: ``points_digest(scan_in_design)``, when the caller has it."""
    digest = digest or points_digest(scan_in_design)
    perm = scan_order(virtual, scan_in_design, digest)
    in_order = scan_in_design[perm]
    d, j = design_nearest(virtual, scan_in_design, threshold, order=perm, digest=digest)  # in scan order
    near, design_index, offset = _near_faces(virtual, in_order, threshold, spacing, nearest=(d[perm], j[perm]))
    normals, planarity = estimate_normals(in_order, subset=near, presorted=True)
    agree = np.abs(np.einsum("ij,ij->i", normals, virtual.normals[design_index])) >= cfg.min_normal_agreement
    ok = np.flatnonzero(agree & (planarity > cfg.min_planarity))
    index = perm[near[ok]]
    back = np.argsort(index)  # in scan order
    return index[back], design_index[ok][back], offset[ok][back]


def _near_faces(
    virtual: VirtualCloud,
    points: np.ndarray,
    threshold: float,
    spacing: float,
    nearest: tuple[np.ndarray, np.ndarray] | None = None,
):
    """The geometric half of ``support``: points within ``threshold`` of their nearest design point and over
    its face. Returns (point index, design point index, signed offset along the face normal).
    ``nearest``: the points' ``design_nearest`` answer, when the caller has it."""
    d, j = design_nearest(virtual, points, threshold) if nearest is None else nearest
    near = np.flatnonzero(np.isfinite(d))
    j = j[near]
    n_design = virtual.normals[j]
    delta = points[near] - virtual.points[j]
    offset = np.einsum("ij,ij->i", delta, n_design)
    delta -= offset[:, None] * n_design
    over = np.sqrt(np.einsum("ij,ij->i", delta, delta)) <= 0.75 * spacing + 0.005  # distance along the face
    return near[over], j[over], offset[over]


def segment(
    virtual: VirtualCloud, registration: Registration, config: ProjectConfig, scan: np.ndarray | None = None
) -> Segments:
    """Scan points supporting each element's design surfaces (scan frame)."""
    if scan is None:
        raise ValueError("the coverage method segments the as-built scan; pass scan=")
    to_design = np.linalg.inv(registration.transform)
    in_design = apply(to_design, scan)
    match = config.thresholds.match
    digest = points_digest(in_design)
    keep, design_index, _ = support(virtual, in_design, match, config.sampling.spacing, config.coverage, digest)
    points = scan[keep]
    # ``measure`` asks the nearest design point of these points again (from the stored segments, in the same
    # process when run in one): its answer is the scan's, row for row, when the points come out the same.
    again = apply(to_design, points)
    if np.array_equal(again, in_design[keep]):
        d, j = design_nearest(virtual, in_design, match, digest=digest)  # kept by ``support``
        _kept(virtual, "nearest", _nearest_key(match, again, points_digest(again)), lambda: (d[keep], j[keep]))
    return Segments(points=points, labels=virtual.labels[design_index].astype(np.int32))


@dataclass(frozen=True)
class CellEvidence:
    covered: np.ndarray  # (C,) bool
    observed: np.ndarray  # (C,) bool: covered, or should have been seen if built
    off_face: np.ndarray  # (C,) bool: a coherent surface just off the face (forms, sub-grade)
    formed: np.ndarray  # (C,) bool: off a side face and proud of it (a form skin)


def sight_lines(
    scan_in_design: np.ndarray, meshes: list[tuple[np.ndarray, np.ndarray]] | None, scanner: ScannerModel
) -> tuple[np.ndarray, np.ndarray, object]:
    """What the visibility model looks through, apart from the cells: the scanner's stations along its path,
    the scan thinned to 5 cm as occluders, and the design meshes' self-occlusion test (None without meshes)."""
    stations = estimate_trajectory(scan_in_design, scanner.sensor_height)
    occluders = scan_in_design[voxel_downsample(scan_in_design, 0.05)]
    return stations, occluders, (mesh_self_occlusion(meshes) if meshes else None)


def cell_evidence(
    virtual: VirtualCloud,
    cells: SurfaceCells,
    supported: tuple[np.ndarray, np.ndarray],
    sight: tuple[np.ndarray, np.ndarray, object],
    scanner: ScannerModel,
    cfg: CoverageConfig,
) -> CellEvidence:
    """``supported``: (design point index, signed offset) of the supporting scan points (``support``);
    ``sight``: the date's ``sight_lines``."""
    design_index, offset = supported
    cell = cells.of_point[design_index]
    n_cells = len(cells.area)
    count = np.bincount(cell, minlength=n_cells)
    # The face offset is judged per patch: concrete sits on the face (mean ~0), a form skin 3-5 cm proud,
    # sub-grade gravel a few cm below a slab top. A cell alone has too few points to tell them apart.
    patch = cells.patch[cell]
    n_patch = cells.patch.max() + 1
    patch_count = np.bincount(patch, minlength=n_patch)
    patch_offset = np.bincount(patch, offset, minlength=n_patch) / np.maximum(patch_count, 1)
    on_face = (patch_count >= cfg.min_patch_support) & (np.abs(patch_offset) <= cfg.max_mean_offset)
    # On a top face, a layer a few cm *above* it (wearing surface, spoil) rests on concrete: still built.
    # Beside a wall the same offset is a form skin, and below a top it is sub-grade: not built.
    patch_up = np.bincount(cells.patch, cells.face == UP, minlength=n_patch) > 0
    overlay = (
        patch_up
        & (patch_count >= cfg.min_patch_support)
        & (patch_offset > cfg.max_mean_offset)
        & (patch_offset <= cfg.max_overlay)
    )
    on_face |= overlay
    covered = (count >= cfg.min_support) & on_face[cells.patch] & (cells.face != DOWN)
    covered |= _bearing_inferred(cells, covered, cfg)
    # A coherent surface just off the face (a form skin outside it, sub-grade below a slab top) shows the
    # place is not concrete yet: seen, and empty.
    off_face = (
        (count >= cfg.min_support)
        & (patch_count[cells.patch] >= cfg.min_patch_support)
        & ~on_face[cells.patch]
        & (cells.face != DOWN)
    )

    stations, occluders, self_occ = sight
    weight, through = observation_weight(
        cells.centre, cells.normal, cells.element, occluders, stations, scanner, self_occ
    )
    # Calibrate returns per unit weight and area on what was seen built, then predict what an empty place
    # would have returned had it been built, counting only beams that went past it.
    calib = covered & (weight > 0)
    kappa = np.median(count[calib] / (weight[calib] * cells.area[calib])) if calib.sum() >= 20 else 0.0
    expected = kappa * through * cells.area
    # Absence is judged per patch, like presence: a far, grazing top gets a fraction of a return per cell,
    # but a patch of such cells that should have returned several and returned none is empty.
    empty_candidate = ~covered & (through > 0) & (cells.face != DOWN)
    patch_expected = np.bincount(cells.patch, np.where(empty_candidate, expected, 0.0), minlength=n_patch)
    seen_empty = empty_candidate & (
        (expected >= cfg.min_expected_returns) | (patch_expected[cells.patch] >= cfg.min_expected_returns)
    )
    observed = covered | off_face | seen_empty
    formed = off_face & (cells.face == SIDE) & (patch_offset[cells.patch] > cfg.max_mean_offset)
    return CellEvidence(covered, observed, off_face, formed)


def _bearing_inferred(cells: SurfaceCells, covered: np.ndarray, cfg: CoverageConfig) -> np.ndarray:
    """A bearing cell is built when an element resting on it is seen built right above (the deck hides the
    abutment seat it sits on, but cannot stand without it)."""
    inferred = np.zeros(len(covered), dtype=bool)
    candidates = np.flatnonzero((cells.bearing >= 0) & ~covered)
    if len(candidates) == 0 or not covered.any():
        return inferred
    built = np.flatnonzero(covered & (cells.face == UP))
    if len(built) == 0:
        return inferred
    tree = radius_index(cells.centre[built, :2])  # in plan: the resting element's top right above the cell
    hits = tree.query_ball_point(cells.centre[candidates, :2], r=cfg.bearing_plan_reach, workers=-1)
    for c, h in zip(candidates, hits):
        if h:
            others = built[h]
            above = cells.centre[others, 2] - cells.centre[c, 2]
            inferred[c] = bool(
                np.any((cells.element[others] == cells.bearing[c]) & (above > 0) & (above < cfg.bearing_reach))
            )
    return inferred


def element_poc(
    cells: SurfaceCells, evidence: CellEvidence, element: int, name: str, cfg: CoverageConfig
) -> ElementResult:
    mine = cells.element == element
    groups = {}
    for f in (UP, SIDE):
        g = mine & (cells.face == f)
        total = cells.area[g].sum()
        seen = cells.area[g & evidence.observed].sum()
        built = cells.area[g & evidence.covered].sum()
        groups[f] = (total, seen, built, bool(total > 0 and seen >= 0.25 and seen >= cfg.min_seen_fraction * total))

    # Measure on the top faces when they are seen and show work (slabs, seats, parapet tops: the report's
    # choice); on the side faces when only they show it (a wall poured in lifts has an empty top). When
    # forms stand against its sides, the lesser share: forms around the rest of a parapet hide its top.
    def share(f):
        return groups[f][2] / groups[f][1] if groups[f][1] > 0 else 0.0

    def works(f):  # seen well, and a real share of it built (not a stray covered cell)
        return groups[f][3] and groups[f][2] >= max(0.1, 0.05 * groups[f][1])

    up_works, side_works = works(UP), works(SIDE)
    side_formed = cells.area[mine & (cells.face == SIDE) & evidence.off_face].sum() >= 0.1 * max(groups[SIDE][1], 1e-9)
    # ... but a few m² of noisy sides (a slab's edges) do not overrule a well-seen top many times larger.
    sides_matter = groups[SIDE][1] >= cfg.sides_matter * groups[UP][1]
    if up_works and side_works and side_formed and sides_matter:
        face = UP if share(UP) <= share(SIDE) else SIDE
    elif up_works:
        face = UP
    elif side_works and (sides_matter or not groups[UP][3]):
        # A slab's top seen well and empty is not overruled by its edges: they lie on its neighbours' faces (an
        # approach slab's sides on the wingwalls, its end on the backwall), which support them when built.
        face = SIDE
    elif groups[UP][3] or groups[SIDE][3]:
        face = UP if groups[UP][1] >= groups[SIDE][1] else SIDE
    else:  # barely seen: take what there is, with its low confidence
        face = UP if groups[UP][2] >= groups[SIDE][2] else SIDE
    total, seen, built, _ = groups[face]
    confidence = float(seen / total) if total > 0 else 0.0
    # Nothing built is a verdict on the whole element: it needs a real share of all its measurable faces
    # seen empty, not a few cells of one face (a top strip above spoil that buries the rest of a wall).
    seen_all = groups[UP][1] + groups[SIDE][1]
    seen_enough = seen_all >= cfg.min_seen_empty * (groups[UP][0] + groups[SIDE][0])
    # Standing in forms, nothing of it showing but a stray cell: the forms hide whether a lift is cast inside
    # (a wall in its forms with nothing poured and one with its first lift cast scan alike). Unknown, not 0 %.
    formed = cells.area[mine & (cells.face == SIDE) & evidence.formed].sum()
    built_any = groups[UP][2] + groups[SIDE][2]
    if (
        formed >= cfg.min_formed_area
        and formed >= cfg.min_formed_share * groups[SIDE][1]
        and built_any <= cfg.max_built_in_forms * formed
    ):
        return ElementResult(name, False, None, 0.0, seen, 0, status=IN_FORMS, confidence=round(confidence, 3))
    if built == 0 and not ((groups[UP][3] or groups[SIDE][3]) and seen_enough):
        return ElementResult(name, False, None, 0.0, seen, 0, status=OCCLUDED, confidence=round(confidence, 3))
    if built == 0:
        return ElementResult(name, False, None, 0.0, seen, 0, status=NOT_STARTED, confidence=round(confidence, 3))
    poc = float(min(100.0, np.floor(100.0 * built / seen + 0.5)))
    group = mine & (cells.face == face)
    status = COMPLETE if poc >= COMPLETE_AT else IN_PROGRESS
    return ElementResult(
        name, True, poc, built, seen, int(np.count_nonzero(group & evidence.covered)), status, round(confidence, 3)
    )


def measure(
    virtual: VirtualCloud,
    registration: Registration,
    segments: Segments,
    config: ProjectConfig,
    scan: np.ndarray | None = None,
    meshes: list[tuple[np.ndarray, np.ndarray]] | None = None,
) -> list[ElementResult]:
    if scan is None:
        raise ValueError("the coverage method measures on the as-built scan; pass scan=")
    t, spacing, cfg = config.thresholds, config.sampling.spacing, config.coverage
    to_design = np.linalg.inv(registration.transform)
    in_design = apply(to_design, scan)
    # The sight lines do not depend on the cells: made beside them, on the other core (the same values).
    with ThreadPoolExecutor(1) as pool:
        sight = pool.submit(sight_lines, in_design, meshes, config.scanner)
        cells = cells_of(virtual, spacing, cfg)
        # The date's segments are its supporting scan points (``segment``): their design points and offsets are
        # re-derived geometrically, without the local normals that selected them (the costly part).
        _, design_index, offset = _near_faces(virtual, apply(to_design, segments.points), t.match, spacing)
        evidence = cell_evidence(virtual, cells, (design_index, offset), sight.result(), config.scanner, cfg)
    return [element_poc(cells, evidence, i, name, cfg) for i, name in enumerate(virtual.names)]


class CoverageMethod:
    """The default method (this module), configured by the project's ``thresholds``, ``sampling``,
    ``scanner`` and ``coverage`` sections."""

    name = "coverage"

    def __init__(self, config: ProjectConfig):
        self.config = config

    def register(self, virtual: VirtualCloud, scan: np.ndarray, coarse: CoarseRegistration, where: str) -> Registration:
        return register(virtual, scan, coarse, self.config, where)

    def segment(self, virtual: VirtualCloud, registration: Registration, scan: np.ndarray) -> Segments:
        return segment(virtual, registration, self.config, scan)

    def measure(self, virtual, registration, segments, scan, meshes) -> list[ElementResult]:
        return measure(virtual, registration, segments, self.config, scan, meshes)
