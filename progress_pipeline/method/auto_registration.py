"""Step 2 without control points (``coarse = "auto"``): find the design in the project's scans when the two
frames are unrelated (any heading, offsets of kilometres), refine it to the centimetre and say how far to
trust it.

The evidence is pooled over the project's scan dates: mobile-lidar scans of one site share a CRS (each
date's GNSS/IMU error is centimetres, left to the per-date fine step), while one date alone rarely pins a
bridge: early dates show a few walls, the deck is flush with the road, and most bridges look alike turned
half a turn. Both frames are taken as levelled (z up), as a georeferenced scan and a design model are;
the residual tilt is left to the 6-DOF steps. The search:

1. plan images of *vertical* surfaces (walls, parapets, edges) of the pooled scan thinned to 0.2 m and of
   the design; for every heading in 2-degree steps one FFT cross-correlation gives the best plan offsets;
2. for the strongest headings and their half-turn twins, a 3-D FFT correlation of voxel occupancy gives
   the translations, each refined by a robust point-to-plane ICP on the thinned cloud;
3. the distinct poses that survive are refined on the pooled scan (normals turned towards each date's
   drive, design faces turned down left out): robust point-to-plane ICP on 0.1 m, then a 1-D search along
   the direction the fit constrains least (along a bridge it is pinned only by the ends of parapets and
   walls, which an ICP does not reach from a metre off), then ICP again; the best and the best different
   pose are polished on 5 cm;
4. each refined pose is scored by the design points with scan support (within ``cfg.support_distance`` along
   the normal, normals agreeing); the best is kept only when enough of the design is supported, no other
   pose comes close (a half-turn twin) or fits more tightly, and sliding it along its weak direction loses
   clearly — otherwise the project fails loudly, naming the figure that failed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import fft, ndimage

from ..config import AutoRegistrationConfig
from ..errors import RegistrationError
from .arrays import column_max, column_min
from .neighbours import Tree
from .point_to_plane import estimate_normals, point_to_plane_icp
from .sampling import voxel_downsample
from .transforms import apply, from_rotation_translation, pose_gap, rotation_z


@dataclass(frozen=True)
class ScanDate:
    """One date's evidence: its points thinned to cfg.refine_voxel and its sensor stations (both scan frame);
    the stations come from the unthinned scan (``visibility.estimate_trajectory``) and orient the normals."""

    points: np.ndarray  # (N, 3)
    stations: np.ndarray  # (K, 3), may be empty


@dataclass(frozen=True)
class Pose:
    transform: np.ndarray  # 4x4 design -> scan
    support: int  # scoring design points with scan support
    rmse: float  # m, point-to-plane residual of the supporting scan points


@dataclass(frozen=True)
class AutoRegistration:
    transform: np.ndarray  # 4x4 design -> scan
    support: float  # share of the design's scoring points supported
    runner_up: float  # support of the best distinct pose over the best's (0: none)
    rmse_ratio: float  # the best pose's support RMS over the runner-up's (0: none)
    slid: float  # weak-direction evidence kept when the pose slides >= cfg.sharp_slide (1: no constraint)
    rmse: float  # m, the best pose's support RMS

    def figures(self) -> dict[str, float]:
        return {
            "support": self.support,
            "runner_up": self.runner_up,
            "rmse_ratio": self.rmse_ratio,
            "slid": self.slid,
            "rmse_m": self.rmse,
        }


def _grid_counts(points: np.ndarray, low: np.ndarray, shape: tuple[int, ...], cell: float) -> np.ndarray:
    """Points per cell of a regular grid (2-D or 3-D) from ``low``; points outside are dropped."""
    index = np.floor((points - low) / cell).astype(np.int64)
    ok = np.all((index >= 0) & (index < np.array(shape)), axis=1)
    flat = np.ravel_multi_index(tuple(index[ok].T), shape)
    return np.bincount(flat, minlength=int(np.prod(shape))).reshape(shape)


def _plan_image(xy: np.ndarray, low: np.ndarray, shape: tuple[int, int], cell: float) -> np.ndarray:
    """Occupancy counts per cell, capped (a dense wall must not outweigh the shape), then smoothed so that
    half a cell of misfit still overlaps."""
    image = _grid_counts(xy, low, shape, cell).astype(float)
    return ndimage.gaussian_filter(np.minimum(image, 3.0), 1.0)


def heading_candidates(design_walls: np.ndarray, scan_walls: np.ndarray, cfg: AutoRegistrationConfig) -> list[float]:
    """Headings (degrees) under which the design's vertical surfaces overlay the scan's best in plan, the
    strongest ``cfg.headings`` distinct ones, each followed by its half-turn twin."""
    centre = design_walls[:, :2].mean(axis=0)
    radius = float(np.max(np.linalg.norm(design_walls[:, :2] - centre, axis=1))) + 2 * cfg.cell
    low = column_min(scan_walls[:, :2]) - radius
    high = column_max(scan_walls[:, :2]) + radius
    shape = tuple(int(s) for s in np.ceil((high - low) / cfg.cell))
    scan_spectrum = fft.rfft2(_plan_image(scan_walls[:, :2], low, shape, cfg.cell), workers=-1)
    anchor = low + np.ceil(radius / cfg.cell) * cfg.cell
    found = []
    for heading in np.arange(0.0, 360.0, cfg.heading_step):
        rotated = (design_walls[:, :2] - centre) @ rotation_z(heading)[:2, :2].T + anchor
        image = _plan_image(rotated, low, shape, cfg.cell)
        correlation = fft.irfft2(scan_spectrum * np.conj(fft.rfft2(image, workers=-1)), s=shape, workers=-1)
        correlation /= np.sqrt((image**2).sum())
        peaks = correlation == ndimage.maximum_filter(correlation, size=int(np.ceil(3.0 / cfg.cell)) | 1, mode="wrap")
        values = np.sort(correlation[peaks])[::-1][: cfg.peaks_per_heading]
        found += [(float(v), float(heading)) for v in values]
    found.sort(key=lambda f: -f[0])
    chosen: list[float] = []
    for _, angle in found:
        if all(_angle_gap(angle, a) > 2 * cfg.heading_step for a in chosen):
            chosen.append(angle)
        if len(chosen) == cfg.headings:
            break
    out = []
    for a in chosen:
        for h in (a, (a + 180.0) % 360.0):
            if all(_angle_gap(h, b) > cfg.heading_step / 2 for b in out):
                out.append(h)
    return out


def _angle_gap(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _voxel_counts(points: np.ndarray, low: np.ndarray, shape: tuple[int, int, int], grid: float) -> np.ndarray:
    return _grid_counts(points, low, shape, grid).astype(np.float32)


class TranslationSearch:
    """Every translation of a turned design against the pooled scan at once, by FFT cross-correlation of
    voxel occupancy. The scan's spectrum is computed once, on a grid padded by the design's radius (whatever
    its heading, the design fits). Score: (wall points on occupied voxels) x (other points on occupied
    voxels), since a deck flush with the road fits wherever it slides along it and walls alone fit many
    wrong poses."""

    def __init__(self, scan: np.ndarray, design_radius: float, design_height: float, cfg: AutoRegistrationConfig):
        self.cfg = cfg
        # Padding (cells): the design's plan radius across, its height up (a turn about z keeps the height).
        pad = np.ceil(np.array([design_radius, design_radius, design_height]) / cfg.grid).astype(int) + 2
        self.low = column_min(scan) - pad * cfg.grid
        self.shape = tuple(int(v) for v in np.ceil((column_max(scan) - self.low) / cfg.grid).astype(int) + pad + 2)
        occupied = ndimage.maximum_filter(np.minimum(_voxel_counts(scan, self.low, self.shape, cfg.grid), 1.0), size=2)
        self.spectrum = fft.rfftn(occupied, workers=-1)

    def peaks(self, walls: np.ndarray, others: np.ndarray, count: int) -> list[np.ndarray]:
        """The ``count`` best translations (at least 2 m apart) taking the turned design onto the scan."""
        cfg = self.cfg
        d_low = np.vstack([walls, others]).min(axis=0)
        maps = [
            fft.irfftn(
                self.spectrum * np.conj(fft.rfftn(_voxel_counts(part, d_low, self.shape, cfg.grid), workers=-1)),
                s=self.shape,
                workers=-1,
            )
            for part in (walls, others)
        ]
        score = (np.maximum(maps[0], 0) * np.maximum(maps[1], 0)).ravel()
        top = np.argpartition(score, -cfg.peak_pool)[-cfg.peak_pool :]
        top = top[np.argsort(score[top])[::-1]]
        cells = np.column_stack(np.unravel_index(top, self.shape))
        chosen: list[np.ndarray] = []
        for cell in cells:
            if all(np.abs(cell - c).max() * cfg.grid >= 2.0 for c in chosen):
                chosen.append(cell)
            if len(chosen) == count:
                break
        return [c * cfg.grid + self.low - d_low for c in chosen]


class _Surface:
    """The scan side of every fit: planar points with PCA normals turned towards the sensor."""

    def __init__(self, points: np.ndarray, normals: np.ndarray):
        self.points, self.normals = points, normals

    @classmethod
    def of_dates(cls, dates: list[ScanDate], voxel: float) -> _Surface:
        """Every date's planar points, normals oriented towards that date's drive, merged on ``voxel``."""
        points, normals = [], []
        for date in dates:
            n, planarity = estimate_normals(date.points)
            keep = planarity > 0.5
            p, n = date.points[keep], n[keep]
            if len(date.stations):
                _, k = Tree(date.stations).query(p, k=1)
                n = np.where((np.einsum("ij,ij->i", n, date.stations[k] - p) < 0)[:, None], -n, n)
            points.append(p)
            normals.append(n)
        p, n = np.vstack(points), np.vstack(normals)
        keep = voxel_downsample(p, voxel)
        return cls(p[keep], n[keep])

    def thinned(self, voxel: float) -> _Surface:
        keep = voxel_downsample(self.points, voxel)
        return _Surface(self.points[keep], self.normals[keep])

    def near(self, design: np.ndarray, margin: float) -> _Surface:
        """The points within ``margin`` of the box around ``design`` (the rest cannot take part in a fit)."""
        inside = np.all(
            (self.points >= column_min(design) - margin) & (self.points <= column_max(design) + margin), axis=1
        )
        return _Surface(self.points[inside], self.normals[inside])

    def facing(self, direction: np.ndarray) -> _Surface:
        """The points whose normal has a component along ``direction`` (scan frame)."""
        keep = np.abs(self.normals @ direction) > 0.3
        return _Surface(self.points[keep], self.normals[keep])


class _Design:
    """The design side, thinned to ``voxel``: points, exact normals, a KD-tree. Faces turned down (deck
    soffits, slab bottoms) are left out: a scanner driving on the ground never sees them, and unoriented
    they would fit the road as well as the tops do (a deck set one thickness too high)."""

    def __init__(self, points: np.ndarray, normals: np.ndarray, voxel: float, cfg: AutoRegistrationConfig):
        self.cfg = cfg
        keep = voxel_downsample(points, voxel)
        keep = keep[normals[keep, 2] > -cfg.facing_down]
        self.points, self.normals = points[keep], normals[keep]
        self.tree = Tree(self.points)


def _fit(design: _Design, scan: _Surface, transform: np.ndarray, stages) -> np.ndarray:
    cfg = design.cfg
    """Robust point-to-plane ICP of the scan onto the design from ``transform`` (design -> scan)."""
    result = point_to_plane_icp(
        scan.points,
        scan.normals,
        design.tree,
        design.points,
        design.normals,
        np.linalg.inv(transform),
        stages=stages,
        iterations_per_stage=20,
        min_normal_agreement=cfg.normal_agreement,
        oriented=True,
    )
    return np.linalg.inv(result.transform)


def _supported(design: _Design, scan: _Surface, transform: np.ndarray) -> tuple[np.ndarray, float]:
    cfg = design.cfg
    """Which scoring design points have a scan point on them under ``transform`` (within cfg.support_distance
    along the design normal, normals agreeing), and the RMS residual of those scan points."""
    to_design = np.linalg.inv(transform)
    current = apply(to_design, scan.points)
    d, j = design.tree.query(current, k=1, distance_upper_bound=cfg.support_distance * 1.5)
    ok = np.flatnonzero(np.isfinite(d))
    n_fixed = design.normals[j[ok]]
    residual = np.einsum("ij,ij->i", current[ok] - design.points[j[ok]], n_fixed)
    agree = np.einsum("ij,ij->i", scan.normals[ok] @ to_design[:3, :3].T, n_fixed) > cfg.normal_agreement
    good = agree & (np.abs(residual) < cfg.support_distance)
    supported = np.zeros(len(design.points), dtype=bool)
    supported[j[ok][good]] = True
    rmse = float(np.sqrt(np.mean(residual[good] ** 2))) if good.any() else float("inf")
    return supported, rmse


def weak_direction(design: _Design, supported: np.ndarray) -> np.ndarray:
    """The translation direction (design frame) the supported design surfaces constrain least: the smallest
    eigenvector of sum n n^T over them (a long bridge: along its axis, pinned only by ends and flares)."""
    n = design.normals[supported]
    _, vectors = np.linalg.eigh(n.T @ n)
    return vectors[:, 0]


def _slide(transform: np.ndarray, direction: np.ndarray, distance: float) -> np.ndarray:
    """``transform`` with the design moved ``distance`` along ``direction`` (design frame) first."""
    shift = np.eye(4)
    shift[:3, 3] = direction * distance
    return transform @ shift


def slide_profile(
    design: _Design, scan: _Surface, transform: np.ndarray, direction: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Offsets along ``direction`` and the weak-direction evidence at each: scoring design points with
    support whose normal has a component along ``direction`` (the only ones that respond to the slide)."""
    cfg = design.cfg
    along = np.abs(design.normals @ direction) > 0.3
    facing = scan.facing(transform[:3, :3] @ direction)
    offsets = np.arange(-cfg.slide_range, cfg.slide_range + cfg.slide_step / 2, cfg.slide_step)
    scores = np.array([(_supported(design, facing, _slide(transform, direction, s))[0] & along).sum() for s in offsets])
    return offsets, scores


def _within(design: _Design, scan: _Surface, transform: np.ndarray, reach: float, cap: int | None = None) -> _Surface:
    cap = cap or design.cfg.fit_points
    """The scan points within ``reach`` of the design placed by ``transform`` (the only ones a fit from there
    can use: terrain and clutter metres away are most of a site's points), evenly thinned to ``cap``."""
    d, _ = design.tree.query(apply(np.linalg.inv(transform), scan.points), k=1, distance_upper_bound=reach)
    keep = np.flatnonzero(np.isfinite(d))
    keep = keep[:: max(1, -(-len(keep) // cap))]
    return _Surface(scan.points[keep], scan.normals[keep])


def refine(design: _Design, scan: _Surface, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cfg = design.cfg
    """A candidate pose refined to a few centimetres: ICP, then the best slide along the weak direction
    (returned, design frame), then ICP again."""
    transform = _fit(
        design, _within(design, scan, start, cfg.fine_stages[0] + cfg.reach_margin), start, cfg.fine_stages
    )
    direction = weak_direction(design, _supported(design, scan, transform)[0])
    offsets, scores = slide_profile(design, scan, transform, direction)
    slid = _slide(transform, direction, offsets[np.argmax(scores)])
    return _fit(
        design, _within(design, scan, slid, cfg.fine_stages[-1] + cfg.reach_margin), slid, cfg.fine_stages[-1:]
    ), direction


def polish(design: _Design, scan: _Surface, transform: np.ndarray) -> np.ndarray:
    cfg = design.cfg
    """The last centimetres, on the full-density pooled scan near the design."""
    return _fit(
        design,
        _within(design, scan, transform, cfg.final_stages[0] + cfg.reach_margin, cfg.polish_points),
        transform,
        cfg.final_stages,
    )


def pinning(design: _Design, scan: _Surface, transform: np.ndarray, direction: np.ndarray) -> float:
    cfg = design.cfg
    """The share of the weak-direction evidence kept when the pose slides cfg.sharp_slide or more along it
    (1: nothing pins it)."""
    offsets, scores = slide_profile(design, scan, transform, direction)
    best = scores[np.argmin(np.abs(offsets))]
    if best < cfg.min_pinning:  # too few faces across the weak direction to say anything
        return 1.0
    return float(scores[np.abs(offsets) >= cfg.sharp_slide].max() / best)


def _distinct(
    a: np.ndarray, b: np.ndarray, at: np.ndarray, cfg: AutoRegistrationConfig, translation: float | None = None
) -> bool:
    """Whether two design -> scan poses place the design (``at``: its points) differently."""
    moved, degrees = pose_gap(a, b, at)
    return moved > (translation or cfg.distinct_translation) or degrees > cfg.distinct_rotation


def candidate_poses(
    design_points: np.ndarray, design_normals: np.ndarray, pooled: _Surface, where: str, cfg: AutoRegistrationConfig
) -> list[np.ndarray]:
    """Steps 1-2: up to cfg.refined_poses distinct design -> scan poses, to ~0.5 m, best supported first."""
    coarse_scan = pooled.thinned(cfg.search_voxel)
    thin = coarse_scan.points
    coarse_design = _Design(design_points, design_normals, cfg.search_voxel, cfg)
    walls = np.abs(coarse_scan.normals[:, 2]) < cfg.vertical
    design_walls = np.abs(coarse_design.normals[:, 2]) < cfg.vertical
    if walls.sum() < 50 or design_walls.sum() < 50:
        raise RegistrationError(
            where, "automatic coarse registration: too few vertical surfaces in the scans or the design"
        )
    plan = coarse_design.points[:, :2]
    radius = float(np.linalg.norm(plan - plan.mean(axis=0), axis=1).max())
    search = TranslationSearch(thin, radius, float(np.ptp(coarse_design.points[:, 2])), cfg)
    starts = []
    for heading in heading_candidates(coarse_design.points[design_walls], coarse_scan.points[walls], cfg):
        rotation = rotation_z(heading)  # within a step of the truth: the first ICP stage takes the rest
        turned = coarse_design.points @ rotation.T
        for shift in search.peaks(turned[design_walls], turned[~design_walls], cfg.peaks_in_3d):
            starts.append(from_rotation_translation(rotation, shift))
    candidates = []
    for start in starts:
        transform = _fit(coarse_design, coarse_scan, start, cfg.coarse_stages)
        candidates.append((int(_supported(coarse_design, coarse_scan, transform)[0].sum()), transform))
    candidates.sort(key=lambda c: -c[0])
    distinct: list[np.ndarray] = []
    for _, transform in candidates:  # poses within the slide range of a better one end up there
        if all(_distinct(transform, other, coarse_design.points, cfg, cfg.slide_range) for other in distinct):
            distinct.append(transform)
        if len(distinct) == cfg.refined_poses:
            break
    return distinct


def auto_register(
    design_points: np.ndarray,
    design_normals: np.ndarray,
    dates: list[ScanDate],
    where: str,
    cfg: AutoRegistrationConfig | None = None,
) -> AutoRegistration:
    """Design -> scan transform found without control points (module docstring). ``design_points`` and
    ``design_normals``: the virtual cloud (design frame); ``dates``: the project's scans (scan frame,
    uncropped). Raises RegistrationError (naming ``where``) when the result is not trustworthy."""
    cfg = cfg or AutoRegistrationConfig()
    pooled = _Surface.of_dates(dates, cfg.refine_voxel)
    distinct = candidate_poses(design_points, design_normals, pooled, where, cfg)
    fine_design = _Design(design_points, design_normals, cfg.score_voxel, cfg)
    fitting = pooled.thinned(cfg.fit_voxel)
    refined = []
    for start in distinct:
        near = fitting.near(apply(start, fine_design.points), cfg.slide_range + cfg.fine_stages[0])
        transform, direction = refine(fine_design, near, start)
        refined.append((int(_supported(fine_design, near, transform)[0].sum()), transform, direction))
    refined.sort(key=lambda r: -r[0])
    # The best pose and the best that differs from it, polished and scored alike on the full-density scan.
    finalists = [refined[0]] + [
        next((r for r in refined[1:] if _distinct(refined[0][1], r[1], fine_design.points, cfg)), None)
    ]
    poses, directions = [], []
    for finalist in filter(None, finalists):
        _, transform, direction = finalist
        near = pooled.near(apply(transform, fine_design.points), cfg.final_stages[0] + cfg.reach_margin)
        transform = polish(fine_design, near, transform)
        supported, rmse = _supported(fine_design, near, transform)
        poses.append(Pose(transform, int(supported.sum()), rmse))
        directions.append(direction)
    order = np.argsort([-p.support for p in poses], kind="stable")
    best = poses[order[0]]
    direction = directions[order[0]]
    runner = poses[order[1]] if len(poses) > 1 else None
    result = AutoRegistration(
        transform=best.transform,
        support=best.support / len(fine_design.points),
        runner_up=runner.support / max(best.support, 1) if runner is not None else 0.0,
        rmse_ratio=best.rmse / runner.rmse if runner is not None and runner.rmse > 0 else 0.0,
        slid=pinning(
            fine_design,
            pooled.near(apply(best.transform, fine_design.points), cfg.slide_range + 0.1),
            best.transform,
            direction,
        ),
        rmse=best.rmse,
    )
    check(result, where, cfg)
    return result


def check(result: AutoRegistration, where: str, cfg: AutoRegistrationConfig) -> None:
    """Fail loudly unless the pose is supported, unique and pinned along its weak direction."""
    if result.support < cfg.min_support:
        raise RegistrationError(
            where,
            f"automatic coarse registration found no pose: the best supports {result.support:.0%} of the design (need {cfg.min_support:.0%}); use control points",
        )
    if result.runner_up > cfg.max_runner_up:
        raise RegistrationError(
            where,
            f"automatic coarse registration is ambiguous: a different pose (often the bridge turned half a turn) fits {result.runner_up:.0%} as well as the best (limit {cfg.max_runner_up:.0%}); use control points or add later scans",
        )
    if result.rmse_ratio > cfg.max_rmse_ratio:
        raise RegistrationError(
            where,
            f"automatic coarse registration is ambiguous: the pose explaining the most fits it {result.rmse_ratio:.2f}x as loosely (RMS) as another pose (limit {cfg.max_rmse_ratio}); use control points or add later scans",
        )
    if result.slid > cfg.max_slid_support:
        raise RegistrationError(
            where,
            f"automatic coarse registration is not pinned along the structure: slid {cfg.sharp_slide} m it keeps {result.slid:.0%} of its support (limit {cfg.max_slid_support:.0%}); use control points",
        )
