"""The basin of a date's registration, and the evidence its pose is judged by (issue 14).

A date's georeference drifts by decimetres between campaigns (mobile lidar without a local base station), and
an ICP started that far off settles in a wrong local minimum whose RMSE over the pairs it chose is as small as
the right one's. Before the fine step, this module searches every pose within ``cfg.window`` metres and
``cfg.heading_range`` degrees of heading of the coarse pose at once: for each heading in ``cfg.heading_step``
steps, a 3-D FFT cross-correlation of voxel occupancy (the design's surfaces against the date's scan, both
thinned to ``cfg.voxel``) scores every translation on a ``cfg.grid`` lattice (the same correlation
``coarse = "auto"`` runs over a whole site, here local to the coarse pose and to one date). The best poses
(distinct by ``cfg.distinct`` metres), the coarse pose, and (default method) the coarse pose moved
``cfg.starts_off`` either way along x, y and z are refined by a robust point-to-plane ICP on the thinned
clouds (correspondences narrowing ``cfg.stages``) and scored by the share of the scan near the design they
explain.

What it returns is used twice:

- the start of the fine step (``SearchResult.start``): the best pose, when it is farther than ``keep_start``
  from the coarse pose (else the coarse pose stands, and a date the coarse step already placed registers
  exactly as before);
- the gate (``judge``), with evidence an ICP's local minimum cannot fake: whether the best pose lies inside the
  searched range (on its edge, or beyond it, the true pose may lie farther still); whether the fine step's pose
  agrees with the search's (two estimates: occupancy correlation with a 4-DOF fit on 0.2 m voxels, and the
  method's own fit on its own points); and, when the start was moved, the fine step's fit from the coarse pose
  as the competing pose: landing together confirms the pose, landing elsewhere the moved pose must explain
  clearly more of the scan near the design (``gate.min_lead``). Its figures (``gate_*``) go into
  registration.csv and the Dagster metadata of ``registration``.

The scan's ground (``ground``) takes no part: it lies level with every unbuilt slab and footing. Two fine
poses from two starts are told apart by what each explains net of what it leaves unexplained (``_Fit.net``);
a pose neither the scan's walls (``_Fit.pinned``) nor its net slid along it (``_Fit.profile``) pin along some
plan direction stays where the coarse step put it along it. Measured in docs/accuracy.md ("the registration
sweep", "After, on by default"): 07-24 recovered from every measured shift to 1 m and heading error to 2 deg (within 0.4 cm); 06-22 (little built,
nothing pins it along the bridge) refused whenever its pose moved along the bridge.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy import fft, ndimage

from ..config import BasinConfig, GateConfig
from ..errors import RegistrationError
from ..model import VirtualCloud
from .arrays import column_max, column_min
from .neighbours import Tree
from .point_to_plane import estimate_normals
from .registration import Registration
from .sampling import voxel_downsample
from .transforms import apply, box_corners, from_rotation_translation, pose_gap, rotation_z


@dataclass(frozen=True)
class SearchResult:
    """Poses are scan -> design (the frame the fine step fits in)."""

    start: np.ndarray  # where the fine step starts (the coarse pose, or the search's best)
    best: np.ndarray  # the search's best pose after its ICP
    moved_m: float  # how far the best pose places the design from the coarse pose (max over its box corners)
    moved_deg: float
    explained: float  # share of the scan near the design the best pose explains
    pinning: float  # ``_Fit.pinning`` at the best pose
    start_explained: float  # ... the coarse pose (refined by the search's ICP) explains
    runner_up: float  # ... the best pose distinct from it (0: none)
    at_edge: bool  # the best pose came from a correlation peak on the edge of the searched range, or lies beyond it
    peak_at_edge: bool  # the strongest correlation peak lies on that edge (the scan's best overlap may lie beyond)
    peak_led: bool  # a correlation peak's fit reaches the best pose (not only the coarse pose refined, moved or not)
    fit: _Fit  # the thinned scan the search fitted (in the coarse frame), to judge poses by
    frame: np.ndarray  # the coarse pose: ``fit``'s points are the scan under it


def _occupancy(points: np.ndarray, low: np.ndarray, shape: tuple[int, ...], grid: float) -> np.ndarray:
    index = np.floor((points - low) / grid).astype(np.int64)
    ok = np.all((index >= 0) & (index < np.array(shape)), axis=1)
    counts = np.bincount(np.ravel_multi_index(tuple(index[ok].T), shape), minlength=int(np.prod(shape)))
    return np.minimum(counts.reshape(shape), 1).astype(np.float32)


def _turn(degrees: float, centre: np.ndarray) -> np.ndarray:
    """A heading turn about the vertical through ``centre`` (4x4)."""
    turn = rotation_z(degrees)
    return from_rotation_translation(turn[:3, :3], centre - turn[:3, :3] @ centre)


def correlation_peaks(design: np.ndarray, scan: np.ndarray, cfg: BasinConfig) -> list[tuple[float, np.ndarray, bool]]:
    """(score, design-frame correction taking the scan onto the design, peak on the searched range's edge) of
    the best translation at every heading, best first. ``design`` and ``scan`` are in the design frame."""
    grid = cfg.grid
    w = int(np.ceil(cfg.window / grid))
    centre = design.mean(axis=0)
    low = column_min(design) - (w + 2) * grid
    shape = tuple(int(v) for v in np.ceil((column_max(design) + (w + 2) * grid - low) / grid).astype(int))
    target = ndimage.maximum_filter(_occupancy(design, low, shape, grid), size=2)
    spectrum = np.conj(fft.rfftn(target, workers=-1))
    out = []
    for heading in np.arange(-cfg.heading_range, cfg.heading_range + cfg.heading_step / 2, cfg.heading_step):
        turn = _turn(float(heading), centre)
        turned = apply(turn, scan)
        occupied = _occupancy(turned, low, shape, grid)
        # c[k] = sum_x target[x] * scan[x - k]... as computed: irfft(S * conj(T)) at k is sum_x S[x + k] T[x]
        c = fft.irfftn(fft.rfftn(occupied, workers=-1) * spectrum, s=shape, workers=-1)
        window = np.roll(c, (w, w, w), axis=(0, 1, 2))[: 2 * w + 1, : 2 * w + 1, : 2 * w + 1]
        k = np.array(np.unravel_index(np.argmax(window), window.shape))
        edge = bool(np.any(k == 0) | np.any(k == 2 * w))
        shift = (k - w) * grid  # the scan sits ``shift`` off the design: move it back
        correction = from_rotation_translation(np.eye(3), -shift) @ turn
        edge |= abs(heading) >= cfg.heading_range - 1e-9
        out.append((float(window.max()), correction, edge))
    out.sort(key=lambda r: -r[0])
    return out


def ground(points: np.ndarray, normals: np.ndarray, cfg: BasinConfig) -> np.ndarray:
    """The scan's ground (mask): level surface within ``cfg.ground_height`` of the lowest scan point within
    ``cfg.ground_radius`` in plan. Ground is no evidence of where the design sits: it lies level with the top of
    every slab, footing and end panel not yet built on it (a small scene whose unbuilt slab's bottom sits on the
    ground: the search's fit slid the design 0.40 m down, the slab's top onto the ground, explaining 3x as much
    of the scan as the true pose). A slab built on the ground stands its thickness above the ground beside it
    and is kept. Pose-independent: the mask is the scan's, whatever the pose."""
    cell = cfg.ground_cell
    low = column_min(points[:, :2])
    ij = np.floor((points[:, :2] - low) / cell).astype(np.int64)
    dims = column_max(ij) + 1
    keys = ij[:, 0] * dims[1] + ij[:, 1]
    # Robust lows (a lidar leaves stray returns below the ground: 0.8 % of a small scene's, to 1.5 m down): per
    # cell the tenth percentile of its heights, over the neighbourhood the tenth percentile of the cells'.
    order = np.lexsort((points[:, 2], keys))
    cells, first, count = np.unique(keys[order], return_index=True, return_counts=True)
    floor = np.full(int(dims[0] * dims[1]), np.inf)
    floor[cells] = points[order[first + (count - 1) // 10], 2]
    size = 2 * int(np.ceil(cfg.ground_radius / cell)) + 1
    floor = ndimage.percentile_filter(floor.reshape(dims), 10, size=size, mode="nearest").ravel()
    return (np.abs(normals[:, 2]) > 0.9) & (points[:, 2] - floor[keys] < cfg.ground_height)


class BasinDesign:
    """The design side of the search, thinned to ``cfg.voxel`` (faces turned down left out: they sit on the
    ground and are never seen): points, normals, the element of each (``labels``; one element when none are
    given), KD-tree. Built once per virtual cloud (``basin_design``)."""

    def __init__(self, points: np.ndarray, normals: np.ndarray, voxel: float, labels: np.ndarray | None = None):
        keep = voxel_downsample(points, voxel)
        keep = keep[normals[keep, 2] > -0.7]
        self.points, self.normals = points[keep], normals[keep]
        self.labels = (
            np.zeros(len(keep), dtype=np.int64) if labels is None else np.asarray(labels)[keep].astype(np.int64)
        )
        self.tree = Tree(self.points)
        self.corners = box_corners(points)


def basin_design(virtual: VirtualCloud, cfg: BasinConfig) -> BasinDesign:
    return virtual.derived(
        ("basin-design", cfg.voxel), lambda: BasinDesign(virtual.points, virtual.normals, cfg.voxel, virtual.labels)
    )


class _Fit:
    """The thinned clouds of the search's ICP and its score."""

    def __init__(self, design: BasinDesign, scan: np.ndarray, cfg: BasinConfig):
        self.cfg = cfg
        self.points, self.normals, self.tree, self.labels = design.points, design.normals, design.tree, design.labels
        thin = scan[voxel_downsample(scan, cfg.voxel)]
        normals, planarity = estimate_normals(thin)
        keep = (planarity > 0.5) & ~ground(thin, normals, cfg)
        self.scan, self.scan_normals = thin[keep], normals[keep]

    def refine(self, start: np.ndarray, every: int = 1) -> np.ndarray:
        """Robust point-to-plane ICP from ``start`` (scan -> design) in heading and translation only: both
        frames are levelled (a GNSS/IMU drift is a shift and a heading; tilts are hundredths of a degree), and
        on an early date, with little built, a free tilt follows the terrain (measured: 1.3 deg). ``every``:
        fit every so many scan points only (a rough fit)."""
        cfg = self.cfg
        pose = start.copy()
        centre = self.points.mean(axis=0)
        moving, moving_normals = self.scan[::every], self.scan_normals[::every]
        for distance in cfg.stages:
            kernel = distance / 3.0
            for _ in range(cfg.iterations):
                current = apply(pose, moving)
                d, j = self.tree.query(current, k=1, distance_upper_bound=distance)
                ok = np.flatnonzero(np.isfinite(d))
                if len(ok) < 10:
                    return pose
                n = self.normals[j[ok]]
                agree = np.abs(np.einsum("ij,ij->i", moving_normals[ok] @ pose[:3, :3].T, n)) >= 0.8
                ok, n = ok[agree], n[agree]
                if len(ok) < 10:
                    return pose
                p = current[ok] - centre
                r = np.einsum("ij,ij->i", current[ok] - self.points[j[ok]], n)
                w = (kernel**2 / (kernel**2 + r**2)) ** 2  # Geman-McClure
                # r + J x = 0, x = (heading, tx, ty, tz): d r / d heading = n . (z x p)
                jac = np.column_stack([n[:, 1] * p[:, 0] - n[:, 0] * p[:, 1], n])
                h = (jac * w[:, None]).T @ jac + 1e-9 * np.eye(4)
                x = np.linalg.solve(h, -(jac * w[:, None]).T @ r)
                step = _turn(float(np.degrees(x[0])), centre)
                step[:3, 3] += x[1:]
                pose = step @ pose
                if abs(x[0]) < 1e-6 and np.linalg.norm(x[1:]) < 1e-4:
                    break
        return pose

    def explained(self, pose: np.ndarray) -> float:
        """The share of the scan within ``cfg.near`` of the design that lies on a face (within
        ``cfg.explain`` along its normal, normals agreeing) under ``pose`` (scan -> design)."""
        near, explained, _, _ = self.counts(pose)
        return float(np.count_nonzero(explained) / len(near)) if len(near) else 0.0

    def counts(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Under ``pose`` (scan -> design): the scan points within ``cfg.near`` of the design (indices), which of
        them are explained (on a face, normals agreeing), and the normals and elements of their nearest design
        points."""
        current = apply(pose, self.scan)
        d, j = self.tree.query(current, k=1, distance_upper_bound=self.cfg.near)
        near = np.flatnonzero(np.isfinite(d))
        n = self.normals[j[near]]
        off = np.abs(np.einsum("ij,ij->i", current[near] - self.points[j[near]], n))
        agree = np.abs(np.einsum("ij,ij->i", self.scan_normals[near] @ pose[:3, :3].T, n)) >= 0.8
        return near, agree & (off <= self.cfg.explain), n, self.labels[j[near]]

    def net(self, pose: np.ndarray) -> int:
        """Per element, the scan points near it that ``pose`` explains less those it leaves unexplained, summed
        over the elements where that is positive. A pose that puts the scan's clutter, forms or misplaced
        concrete next to an element the scan shows pays for it (a shelter 0.5 m around a block: the pose moving
        its wall onto the block's face explains more, and leaves more unexplained). An element the scan
        explains no more than it leaves unexplained near it is most likely not built yet: what lies near its
        faces (ground, fill, the girders under an unbuilt deck) is neither evidence for nor against a pose,
        and a pose that lines the scan up with it instead of with what is built gains nothing (dev bridge 105,
        2017-11-18: the fit 28 cm off, the design 27 cm down, puts the girders' tops on the unbuilt deck's top
        and the fill on the unbuilt approach slabs'; its net over the whole design is 4533 against 3858 of the
        fit from the coarse pose, 0.2 cm from the truth; per element 5233 against 6178)."""
        _, explained, _, element = self.counts(pose)
        size = int(self.labels.max()) + 1 if len(self.labels) else 1
        net = 2 * np.bincount(element, explained, minlength=size) - np.bincount(element, minlength=size)
        return int(np.maximum(net, 0).sum())

    def walls(self, pose: np.ndarray, shift: np.ndarray | None = None) -> tuple[int, np.ndarray]:
        """(Explained scan points on the design's walls, |n_z| < 0.5, under ``pose`` moved by ``shift`` in the
        design frame; the 2x2 scatter of those walls' horizontal normals)."""
        if shift is not None:
            pose = from_rotation_translation(np.eye(3), shift) @ pose
        _, explained, n, _ = self.counts(pose)
        on_walls = explained & (np.abs(n[:, 2]) < 0.5)
        h = n[on_walls, :2]
        return int(np.count_nonzero(on_walls)), h.T @ h

    def pinned(self, pose: np.ndarray, distance: float) -> tuple[float, np.ndarray]:
        """How well the walls pin ``pose`` in plan along their weakest direction: the share of their explained
        points lost when the pose slides ``distance`` along it (the lesser of the two ways), and the direction
        (design frame). Measured on the demo at the true pose, 20 cm along the bridge: 07-24 11 %, 06-22 2-4 %."""
        count, scatter = self.walls(pose)
        _, vectors = np.linalg.eigh(scatter)
        weak = np.r_[vectors[:, 0], 0.0]
        if count == 0:
            return 0.0, weak
        kept = max(self.walls(pose, s * distance * weak)[0] for s in (-1.0, 1.0))
        return float(max(0.0, 1.0 - kept / count)), weak

    def profile(self, pose: np.ndarray, direction: np.ndarray, gate: GateConfig) -> tuple[np.ndarray, np.ndarray]:
        """``net`` of ``pose`` slid ``gate.profile_distance`` to ``gate.profile_reach`` either way along
        ``direction`` (design frame), in ``gate.profile_step`` steps: (the slides, signed; their nets). Farther
        than a correction the fine step makes, nearer than the searched range. Along a direction the scan pins
        every slide explains less; where it does not, some slide explains as much. Not a test of a local minimum:
        a slide that lines forms up with the element in them explains more (a wall in forms, nothing of its
        concrete showing: slid 0.47 m, 1.53x the net of the true pose)."""
        one_way = np.arange(gate.profile_distance, gate.profile_reach + gate.profile_step / 2, gate.profile_step)
        slides = np.concatenate([-one_way[::-1], one_way])
        nets = [self.net(from_rotation_translation(np.eye(3), s * direction) @ pose) for s in slides]
        return slides, np.array(nets, dtype=float)

    def pinning(self, pose: np.ndarray) -> float:
        """How well the explained scan points pin the pose in its weakest translation direction: the smallest
        eigenvalue of the mean n n^T of their faces' normals (1/3 when every direction is pinned alike, 0 when
        one is free: a deck and a road slide along each other)."""
        current = apply(pose, self.scan)
        d, j = self.tree.query(current, k=1, distance_upper_bound=self.cfg.explain)
        ok = np.flatnonzero(np.isfinite(d))
        if len(ok) < 10:
            return 0.0
        n = self.normals[j[ok]]
        return float(np.linalg.eigvalsh(n.T @ n / len(n))[0])


NEARBY_EVERY = 3  # the rough fit from a nearby start uses every third scan point (``search``)


def search(
    design: BasinDesign,
    scan: np.ndarray,
    start: np.ndarray,
    cfg: BasinConfig,
    keep_start: float,
    starts_off: tuple[float, ...] = (),
) -> SearchResult:
    """The local search around ``start`` (scan -> design): see the module's docstring. ``keep_start``: a best
    pose this close to the start (m, over the design's box corners) leaves the start as it was. ``starts_off``:
    the search's ICP also starts this far from ``start`` either way along x, y and z (``cfg.starts_off`` for
    the default method)."""
    in_design = apply(start, scan)
    lo = design.corners.min(axis=0) - cfg.window - 1.0
    hi = design.corners.max(axis=0) + cfg.window + 1.0
    inside = np.all((in_design >= lo) & (in_design <= hi), axis=1)
    fit = _Fit(design, in_design[inside], cfg)
    peaks = correlation_peaks(design.points, fit.scan, cfg)
    corners = design.corners
    # The best few peaks (distinct headings or translations) refined; the coarse pose itself competes too.
    # ... and the coarse pose moved a few decimetres each way: on a date with little built the correlation's
    # peaks lie metres off and the ICP from the coarse pose alone can settle in a minimum farther off than it
    # started (the sweep's 06-22 x +0.25 m: from the coarse pose 0.44 m off, from 0.3 m up or across 0.14 m).
    nearby = [
        from_rotation_translation(np.eye(3), s * d * axis)
        for d in starts_off
        for axis in np.eye(3)
        for s in (-1.0, 1.0)
    ]
    candidates = [np.eye(4)] + [c for _, c, _ in peaks[: cfg.candidates]]
    edges = [False] + [e for _, _, e in peaks[: cfg.candidates]]
    refined, scores = [], []
    for c in candidates:
        pose = fit.refine(c)
        refined.append(pose)
        scores.append(fit.explained(pose))
    # A nearby start is fitted roughly first (every third point: six full fits made the search 1.6 s slower on
    # the 6 M epoch); one that comes back to the coarse pose's fit says nothing new and drops out, one that
    # lands elsewhere is fitted again on every point (finished from the rough pose with the last stage only it
    # landed 10 cm from the truth on the sweep's 06-22 z +0.5 m, fitted again 1 cm).
    for c in nearby:
        if pose_gap(fit.refine(c, every=NEARBY_EVERY), refined[0], corners)[0] <= cfg.explain:
            continue
        pose = fit.refine(c)
        refined.append(pose)
        scores.append(fit.explained(pose))
        edges.append(False)
    order = np.argsort(scores)[::-1]
    best = refined[order[0]]
    runner_up = 0.0
    for i in order[1:]:
        gap, degrees = pose_gap(best, refined[i], corners)
        if gap > cfg.distinct:
            runner_up = scores[i]
            break
    moved, degrees = pose_gap(np.eye(4), best, corners)
    # On the edge: the best pose came from a peak on the edge of the searched range, or lies beyond it.
    at_edge = edges[order[0]] or moved >= cfg.window or degrees >= cfg.heading_range
    # The start moves only to a pose another start led to: the coarse pose refined by the search's ICP alone
    # is no independent evidence (on a slab whose bottom sits on the ground it slid 0.4 m down onto it).
    chosen = np.eye(4) if moved <= keep_start or order[0] == 0 else best
    # Led by a correlation peak: one of the peaks' fits reaches the best pose (explains as much; a peak and the
    # coarse pose often refine to the same pose), independent evidence the fine step must then agree with.
    from_peak = any(scores[i] >= scores[order[0]] for i in range(1, 1 + min(cfg.candidates, len(peaks))))
    return SearchResult(
        start=chosen @ start,
        best=best @ start,
        moved_m=float(moved),
        moved_deg=float(degrees),
        explained=float(scores[order[0]]),
        pinning=fit.pinning(best),
        start_explained=float(scores[0]),
        runner_up=float(runner_up),
        at_edge=bool(at_edge),
        peak_at_edge=bool(peaks[0][2]) if peaks else False,
        peak_led=bool(from_peak),
        fit=fit,
        frame=start,
    )


def net_of(found: SearchResult, pose: np.ndarray) -> int:
    """``_Fit.net`` of a pose (scan -> design) on the date's scan the search thinned."""
    return found.fit.net(pose @ np.linalg.inv(found.frame))


def judge(
    found: SearchResult,
    fine: np.ndarray,
    corners: np.ndarray,
    basin: BasinConfig,
    gate: GateConfig,
    where: str,
    second: tuple[np.ndarray, int, int] | None = None,
    fine_travels: bool = True,
) -> dict:
    """The gate: the date's pose ``fine`` (scan -> design, after the fine step) is accepted only when

    - the search's best pose lies inside the searched range (on its edge the true pose may lie beyond), and so
      does its strongest correlation peak, whichever pose the refinement preferred (the sweep's 07-24 x +2 m:
      every one of the best peaks on the edge, the coarse pose refined explaining most, the fine step 2.1 m off);
    - an independent estimate agrees with it: the search's best (a 4-DOF fit on 0.2 m voxels from a correlation
      peak) within ``gate.max_gap``, or, with ``second`` = (the fine step's pose from the other start, net of
      ``fine``, net of that pose: ``_Fit.net``), that pose within ``gate.max_gap``, or ``fine`` explaining
      ``gate.min_lead`` times its net, or 1 / (1 - ``gate.min_profile_drop``) times where the net slid along the
      weak direction pins it (below) (the pose then depends on where the fit starts, and the one found must be
      clearly better). When the search's best is only the coarse pose refined by its own fit (no peak led
      elsewhere) and the start was not moved, there is no independent estimate to agree with: with
      ``fine_travels`` (the default method, whose fine step reaches far from where it starts) the fine step's
      fit from the coarse pose is the finer estimate of the same start and is taken (``gate_search_net``, the
      search's fit's net, beside ``gate_fine_net``, does not tell which is right: docs/accuracy.md, the sweep's
      re-run on main 5900822); without it (spr811, whose 7 cm pairs cannot move the pose farther than that)
      the fine pose must lie within ``gate.max_gap`` of the search's like any other;
    - the scan pins it in plan: sliding it ``gate.pin_distance`` along the walls' weakest direction loses at
      least ``gate.min_pin`` of their explained points, or sliding it ``gate.profile_distance`` to
      ``gate.profile_reach`` each way (``_Fit.profile``) leaves at least ``gate.min_profile_drop`` less net
      (the ends of a deck, of parapets and wingwalls pin it too: the sweep's 08-22 y +0.1 m, the walls losing
      3.7 %, the net 1.4 %), or else it lies within ``gate.max_unpinned_move`` of the coarse pose along that
      direction (the scan does not say where the date sits along it: only the control points do).

    Else the date is refused (``RegistrationError`` with the figures). Returns the figures (``gate_*``:
    registration.csv and the registration asset's metadata)."""
    gap, _ = pose_gap(np.linalg.inv(found.best), np.linalg.inv(fine), corners)
    in_fit = fine @ np.linalg.inv(found.frame)
    pin, weak = found.fit.pinned(in_fit, gate.pin_distance)
    fine_net = found.fit.net(in_fit)
    # The net slid along the weak direction: its drop each way says whether the scan pins the pose there too.
    slides, along_nets = found.fit.profile(in_fit, weak, gate)
    drop = min(fine_net - along_nets[slides < 0].max(), fine_net - along_nets[slides > 0].max()) / max(fine_net, 1)
    # How far the fine pose places the design from the coarse pose along the weak direction (at its centre).
    centre = corners.mean(axis=0)
    along = abs(float((apply(found.frame @ np.linalg.inv(fine), centre[None])[0] - centre) @ weak))
    figures = {
        "gate_search_moved_m": round(found.moved_m, 4),
        "gate_search_moved_deg": round(found.moved_deg, 4),
        "gate_explained": round(found.explained, 4),
        "gate_pinning": round(found.pinning, 4),
        "gate_start_explained": round(found.start_explained, 4),
        "gate_runner_up": round(found.runner_up, 4),
        "gate_at_edge": bool(found.at_edge),
        "gate_peak_at_edge": bool(found.peak_at_edge),
        "gate_peak_led": bool(found.peak_led),
        "gate_fine_vs_search_m": round(float(gap), 4),
        "gate_fine_vs_other_start_m": float("nan"),  # (with ``second`` only)
        "gate_fine_net": fine_net,
        "gate_search_net": net_of(found, found.best),
        "gate_other_start_net": float("nan"),
        "gate_wall_pin": round(pin, 4),
        "gate_unpinned_move_m": round(along, 4),
        "gate_profile_drop": round(float(drop), 4),
    }
    moved_start = not np.array_equal(found.start, found.frame)
    confirmed = gap <= gate.max_gap or (fine_travels and not found.peak_led and not moved_start)
    lead = None
    if second is not None:
        other = pose_gap(np.linalg.inv(second[0]), np.linalg.inv(fine), corners)[0]
        figures["gate_fine_vs_other_start_m"] = round(float(other), 4)
        figures["gate_fine_net"] = int(second[1])
        figures["gate_other_start_net"] = int(second[2])
        if other <= gate.max_gap:
            confirmed = True
        else:  # the pose depends on where the fit starts: the one taken must explain clearly more
            lead = second[1] / max(second[2], 1)
            # ... by min_lead, or by the share every pose slid along the weak direction explains less when that
            # pins it (the sweep's 08-22 y +0.5 m: 0.3 cm from the truth, the other fit 0.69 m along, 1.012x)
            pinned_lead = drop >= gate.min_profile_drop and lead >= 1 / (1 - gate.min_profile_drop)
            confirmed = (lead >= gate.min_lead or pinned_lead) and second[1] > 0
    seen = (
        f"its best pose explains {100 * found.explained:.0f} % of the scan near the design, the best other "
        f"{100 * found.runner_up:.0f} %"
    )
    if found.peak_at_edge and not found.at_edge:
        problem = (
            f"the strongest correlation peak of the search lies on the edge of the {basin.window:g} m / "
            f"{basin.heading_range:g} deg searched around the coarse pose ({seen}), so the scan may sit beyond "
            "it; date not measured"
        )
    elif found.at_edge:
        problem = (
            f"the scan sits {found.moved_m:.2f} m / {found.moved_deg:.1f} deg or more from where the coarse step puts "
            f"it: the best pose lies on the edge of the {basin.window:g} m / {basin.heading_range:g} deg searched "
            f"around it ({seen}), so the true pose may lie beyond; date not measured"
        )
    elif not confirmed and lead is not None and gap <= gate.max_gap:
        problem = (
            f"the scan sits {found.moved_m:.2f} m from where the coarse step puts it, and the fine step lands "
            f"{figures['gate_fine_vs_other_start_m']:.2f} m apart from the search's pose and from the coarse pose; "
            f"the better explains {lead:.3f}x as much of the scan near the design, net of what it leaves "
            f"unexplained (at least {gate.min_lead:g}x needed to tell, or {1 / (1 - gate.min_profile_drop):.3f}x "
            f"where the net slid along the walls' weakest direction pins the pose): date not measured"
        )
    elif not confirmed:
        other = (
            ""
            if second is None
            else f", and {figures['gate_fine_vs_other_start_m']:.2f} m from its fit from the coarse pose"
        )
        problem = (
            f"the fine registration lands {gap:.2f} m from the pose the correlation search found "
            f"{found.moved_m:.2f} m from the coarse one{other} (at most {gate.max_gap:g} m; {seen}): no two "
            "estimates of the pose agree; date not measured"
        )
    elif pin < gate.min_pin and drop < gate.min_profile_drop and along > gate.max_unpinned_move:
        problem = (
            f"the scan's walls do not pin the pose along the design's bearing {np.degrees(np.arctan2(weak[1], weak[0])) % 180:.0f} deg "
            f"(sliding {gate.pin_distance:g} m along it loses {100 * pin:.0f} % of their explained points, "
            f"{100 * gate.min_pin:.0f} % needed; slid {gate.profile_distance:g}-{gate.profile_reach:g} m it explains "
            f"{100 * drop:.1f} % less net, {100 * gate.min_profile_drop:g} % needed), and the registration places "
            f"the design {along:.2f} m from where "
            f"the coarse step puts it along that bearing (at most {gate.max_unpinned_move:g} m): date not measured"
        )
    else:
        return figures
    error = RegistrationError(where, problem)
    error.figures = figures
    raise error


def _unless_lost(fit_from_coarse) -> Registration | None:
    """The second opinion's fit, or None where it found no scan surface near the design from the coarse pose: a
    metre off in height every face starts out of the fine step's reach (the sweep's 06-22 z +1 m), while the search
    led the fit to where the scan lies. The date is then judged on the search's evidence alone."""
    try:
        return fit_from_coarse.result()
    except RegistrationError:
        return None


def register(
    virtual: VirtualCloud,
    scan: np.ndarray,
    coarse_transform: np.ndarray,
    basin: BasinConfig,
    gate: GateConfig,
    where: str,
    fit: Callable[[np.ndarray, bool], Registration | None],
    keep_start: float,
    second_opinion: bool,
    fine_travels: bool = True,
    starts_off: tuple[float, ...] = (),
) -> Registration:
    """The basin, a method's fine step, the gate, for both methods. Every pose within ``basin`` of the coarse one
    is searched first (``search``); ``fit(start, give_up)`` (the method's fine step from ``start``, scan ->
    design; with ``give_up``, None for a fit that slides beyond its reach) starts from the search's best when
    that is farther than ``keep_start`` from the coarse pose and a start other than the coarse pose (a
    correlation peak, or the coarse pose moved ``starts_off``) led there, else from the coarse pose. With
    ``second_opinion`` the fit from the coarse pose is made too when the start was moved: the one of the two
    that explains ``gate.min_lead`` times the other's net (``_Fit.net``) is taken, and the gate (``judge``)
    refuses the date when neither does and they land apart. ``fine_travels``: see ``judge``; ``starts_off``:
    see ``search``."""
    coarse_start = np.linalg.inv(coarse_transform)
    # The fit from the coarse pose is needed whatever the search finds when there is a second opinion (it is the
    # fit, or the second opinion): made beside the search, on the other core (numpy and the KD-tree release the
    # lock; the same arithmetic, so the same pose).
    with ThreadPoolExecutor(max_workers=1) as pool:
        from_coarse = pool.submit(fit, coarse_start, True) if second_opinion else None
        found = search(basin_design(virtual, basin), scan, coarse_start, basin, keep_start, starts_off)
        moved = not np.array_equal(found.start, coarse_start)
        registration = None if moved or from_coarse is None else from_coarse.result()
        if registration is None:  # moved, no second opinion, or the fit from the coarse pose slid beyond its reach
            registration = fit(found.start, False)
    if registration is None or not np.isfinite(registration.rmse):
        return registration
    fine = np.linalg.inv(registration.transform)
    second = None
    if second_opinion and moved:
        other = _unless_lost(from_coarse)
        if other is not None and np.isfinite(other.rmse):
            pose = np.linalg.inv(other.transform)
            nets = net_of(found, fine), net_of(found, pose)
            second = (pose, nets[0], nets[1])
            if nets[1] >= gate.min_lead * max(nets[0], 1):  # the fit from the coarse pose clearly explains more
                registration, fine, second = other, pose, (fine, nets[1], nets[0])
    corners = basin_design(virtual, basin).corners
    figures = judge(found, fine, corners, basin, gate, where, second=second, fine_travels=fine_travels)
    return dataclasses.replace(registration, figures=figures)
