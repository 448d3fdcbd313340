"""The basin of a date's registration, and the evidence its pose is judged by (issue 14).

A date's georeference drifts by decimetres between campaigns (mobile lidar without a local base station), and
an ICP started that far off settles in a wrong local minimum whose RMSE over the pairs it chose is as small as
the right one's. Before the fine step, this module searches every pose within ``cfg.window`` metres and
``cfg.heading_range`` degrees of heading of the coarse pose at once: for each heading in ``cfg.heading_step``
steps, a 3-D FFT cross-correlation of voxel occupancy (the design's surfaces against the date's scan, both
thinned to ``cfg.voxel``) scores every translation on a ``cfg.grid`` lattice (the same correlation
``coarse = "auto"`` runs over a whole site, here local to the coarse pose and to one date). The best poses
(distinct by ``cfg.distinct`` metres) are refined by a robust point-to-plane ICP on the thinned clouds
(correspondences narrowing ``cfg.stages``) and scored by the share of the scan near the design they explain.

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

Measured in docs/accuracy.md ("the registration sweep"): the search alone places 07-24 and 08-22 of the demo
within 0.8-1.7 cm from every shift up to 1 m and every heading error up to 2 deg; on 06-22 (little built) it
cannot, and the gate refuses those dates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import fft, ndimage

from ..config import BasinConfig, GateConfig
from ..errors import RegistrationError
from ..model import VirtualCloud
from .neighbours import Tree
from .point_to_plane import estimate_normals
from .sampling import voxel_downsample
from .transforms import apply, from_rotation_translation, pose_gap, rotation_z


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
    at_edge: bool  # the best correlation peak lies on the edge of the searched range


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
    low = design.min(axis=0) - (w + 2) * grid
    shape = tuple(int(v) for v in np.ceil((design.max(axis=0) + (w + 2) * grid - low) / grid).astype(int))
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


class BasinDesign:
    """The design side of the search, thinned to ``cfg.voxel`` (faces turned down left out: they sit on the
    ground and are never seen): points, normals, KD-tree. Built once per virtual cloud (``basin_design``)."""

    def __init__(self, points: np.ndarray, normals: np.ndarray, voxel: float):
        keep = voxel_downsample(points, voxel)
        keep = keep[normals[keep, 2] > -0.7]
        self.points, self.normals = points[keep], normals[keep]
        self.tree = Tree(self.points)
        a, b = points.min(axis=0), points.max(axis=0)
        self.corners = np.array([[x, y, z] for x in (a[0], b[0]) for y in (a[1], b[1]) for z in (a[2], b[2])])


def basin_design(virtual: VirtualCloud, cfg: BasinConfig) -> BasinDesign:
    return virtual.derived(("basin-design", cfg.voxel), lambda: BasinDesign(virtual.points, virtual.normals, cfg.voxel))


class _Fit:
    """The thinned clouds of the search's ICP and its score."""

    def __init__(self, design: BasinDesign, scan: np.ndarray, cfg: BasinConfig):
        self.cfg = cfg
        self.points, self.normals, self.tree = design.points, design.normals, design.tree
        thin = scan[voxel_downsample(scan, cfg.voxel)]
        normals, planarity = estimate_normals(thin)
        self.scan, self.scan_normals = thin[planarity > 0.5], normals[planarity > 0.5]

    def refine(self, start: np.ndarray) -> np.ndarray:
        """Robust point-to-plane ICP from ``start`` (scan -> design) in heading and translation only: both
        frames are levelled (a GNSS/IMU drift is a shift and a heading; tilts are hundredths of a degree), and
        on an early date, with little built, a free tilt follows the terrain (measured: 1.3 deg)."""
        cfg = self.cfg
        pose = start.copy()
        centre = self.points.mean(axis=0)
        for distance in cfg.stages:
            kernel = distance / 3.0
            for _ in range(cfg.iterations):
                current = apply(pose, self.scan)
                d, j = self.tree.query(current, k=1, distance_upper_bound=distance)
                ok = np.flatnonzero(np.isfinite(d))
                if len(ok) < 10:
                    return pose
                n = self.normals[j[ok]]
                agree = np.abs(np.einsum("ij,ij->i", self.scan_normals[ok] @ pose[:3, :3].T, n)) >= 0.8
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
        current = apply(pose, self.scan)
        d, j = self.tree.query(current, k=1, distance_upper_bound=self.cfg.near)
        near = np.flatnonzero(np.isfinite(d))
        if len(near) == 0:
            return 0.0
        n = self.normals[j[near]]
        off = np.abs(np.einsum("ij,ij->i", current[near] - self.points[j[near]], n))
        agree = np.abs(np.einsum("ij,ij->i", self.scan_normals[near] @ pose[:3, :3].T, n)) >= 0.8
        return float(np.count_nonzero(agree & (off <= self.cfg.explain)) / len(near))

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


def search(
    design: BasinDesign, scan: np.ndarray, start: np.ndarray, cfg: BasinConfig, keep_start: float
) -> SearchResult:
    """The local search around ``start`` (scan -> design): see the module's docstring. ``keep_start``: a best
    pose this close to the start (m, over the design's box corners) leaves the start as it was."""
    in_design = apply(start, scan)
    lo = design.corners.min(axis=0) - cfg.window - 1.0
    hi = design.corners.max(axis=0) + cfg.window + 1.0
    inside = np.all((in_design >= lo) & (in_design <= hi), axis=1)
    fit = _Fit(design, in_design[inside], cfg)
    peaks = correlation_peaks(design.points, fit.scan, cfg)
    corners = design.corners
    # The best few peaks (distinct headings or translations) refined; the coarse pose itself competes too.
    candidates = [np.eye(4)] + [c for _, c, _ in peaks[: cfg.candidates]]
    edges = [False] + [e for _, _, e in peaks[: cfg.candidates]]
    refined, scores = [], []
    for c in candidates:
        pose = fit.refine(c)
        refined.append(pose)
        scores.append(fit.explained(pose))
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
    # The start moves only to a pose a correlation peak led to: the coarse pose refined by the search's ICP
    # alone is no independent evidence (on a slab whose bottom sits on the ground it slid 0.4 m down onto it).
    chosen = np.eye(4) if moved <= keep_start or order[0] == 0 else best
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
    )


def explained_share(design: BasinDesign, scan: np.ndarray, pose: np.ndarray, cfg: BasinConfig) -> float:
    """``_Fit.explained`` of a pose (scan -> design) on the whole date's scan."""
    in_design = apply(pose, scan)
    lo, hi = design.corners.min(axis=0) - cfg.near, design.corners.max(axis=0) + cfg.near
    return _Fit(design, in_design[np.all((in_design >= lo) & (in_design <= hi), axis=1)], cfg).explained(np.eye(4))


def needs_second_opinion(found: SearchResult, fine: np.ndarray, corners: np.ndarray, gate: GateConfig) -> bool:
    """Whether the fine pose (scan -> design) lands farther from the search's best than ``gate.max_gap``."""
    return pose_gap(np.linalg.inv(found.best), np.linalg.inv(fine), corners)[0] > gate.max_gap


def judge(
    found: SearchResult,
    fine: np.ndarray,
    corners: np.ndarray,
    basin: BasinConfig,
    gate: GateConfig,
    where: str,
    second: tuple[np.ndarray, float, float] | None = None,
) -> dict:
    """The gate: the date's pose ``fine`` (scan -> design, after the fine step) is accepted only when the search
    found its best pose inside the searched range and the fine step's pose agrees with it; else the date is
    refused (``RegistrationError``, with the figures). ``second``: the fine step's pose from the other start
    (the coarse pose, when the fine step started from the search's): landing within ``gate.max_gap`` of
    ``fine`` confirms it as well; landing elsewhere, ``fine`` must explain ``gate.min_lead`` times as much of
    the scan near the design. ``second``: (pose, explained share of ``fine``, of the pose). Returns the figures (``gate_*``: registration.csv)."""
    gap, _ = pose_gap(np.linalg.inv(found.best), np.linalg.inv(fine), corners)
    figures = {
        "gate_search_moved_m": round(found.moved_m, 4),
        "gate_search_moved_deg": round(found.moved_deg, 4),
        "gate_explained": round(found.explained, 4),
        "gate_pinning": round(found.pinning, 4),
        "gate_start_explained": round(found.start_explained, 4),
        "gate_runner_up": round(found.runner_up, 4),
        "gate_at_edge": bool(found.at_edge),
        "gate_fine_vs_search_m": round(float(gap), 4),
        "gate_fine_vs_other_start_m": float("nan"),  # (with ``second`` only)
        "gate_fine_explained": float("nan"),
        "gate_other_start_explained": float("nan"),
    }
    confirmed = gap <= gate.max_gap
    lead = None
    if second is not None:
        other = pose_gap(np.linalg.inv(second[0]), np.linalg.inv(fine), corners)[0]
        figures["gate_fine_vs_other_start_m"] = round(float(other), 4)
        figures["gate_fine_explained"] = round(second[1], 4)
        figures["gate_other_start_explained"] = round(second[2], 4)
        if other > gate.max_gap:  # the pose depends on where the fit starts: the one found must explain more
            lead = second[1] / max(second[2], 1e-9)
            confirmed &= lead >= gate.min_lead
        else:
            confirmed = True
    seen = (
        f"its best pose explains {100 * found.explained:.0f} % of the scan near the design, the best other "
        f"{100 * found.runner_up:.0f} %"
    )
    if found.at_edge:
        problem = (
            f"the scan sits {found.moved_m:.2f} m / {found.moved_deg:.1f} deg or more from where the coarse step puts "
            f"it: the best pose lies on the edge of the {basin.window:g} m / {basin.heading_range:g} deg searched "
            f"around it ({seen}), so the true pose may lie beyond; date not measured"
        )
    elif not confirmed and lead is not None and gap <= gate.max_gap:
        problem = (
            f"the scan sits {found.moved_m:.2f} m from where the coarse step puts it, and the pose found there "
            f"explains {100 * second[1]:.0f} % of the scan near the design against "
            f"{100 * second[2]:.0f} % for the fit from the coarse pose {figures['gate_fine_vs_other_start_m']:.2f} m "
            f"away (the found pose must explain {gate.min_lead:g}x as much): date not measured"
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
    else:
        return figures
    error = RegistrationError(where, problem)
    error.figures = figures
    raise error
