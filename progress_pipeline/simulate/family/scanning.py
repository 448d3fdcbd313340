"""The scanner's drives on a family site: straight passes over the deck's open lanes, or along a haul road
beside the bridge (down its ramps into the valley and back up: a polyline of straight segments), and the
ray casting of one date's passes with the demo's 64-beam lidar.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..lidar import RayScene, ScannerConfig, Trajectory, plan_azimuth_steps, simulate_pass
from .design import Design, sidewalk_y
from .params import P_PASS_POINTS, stream
from .sequence import PassPlan
from .site import ACWS_THICKNESS, SiteDate, SiteScene
from .terrain import haul_profile, side_road_y, site_crop

RUN_IN = 25.0  # the drive starts and ends this far beyond the crop
LANE_CENTER = 1.95  # lane centre from the curb face
SENSOR_HEIGHT = ScannerConfig().sensor_height
NOISY_PASS_FACTOR = 1.5
MAX_NOISE = 0.06


def lane_y(design: Design, side: str) -> float:
    p = design.params
    if side == "R":
        curb = sidewalk_y(p, "R")[1] if "R" in p.sidewalks else (p.parapet_base if "R" in p.parapets else 0.4)
        return curb + LANE_CENTER
    curb = (
        sidewalk_y(p, "L")[0]
        if "L" in p.sidewalks
        else (p.width - p.parapet_base if "L" in p.parapets else p.width - 0.4)
    )
    return curb - LANE_CENTER


def pass_polyline(design: Design, plan: PassPlan, acws: bool) -> np.ndarray:
    """Sensor positions (K, 3) at the knots of a pass, in driving order."""
    crop = site_crop(design)
    x0, x1 = crop.xi[0] - RUN_IN, crop.xi[1] + RUN_IN
    if plan.line == "lane":
        y = lane_y(design, plan.side) + plan.offset
        z = SENSOR_HEIGHT + (ACWS_THICKNESS if acws else 0.0)
        xi, zs = np.array([x0, x1]), np.array([z, z])
    else:
        y = side_road_y(design, plan.side) + plan.offset
        kx, kz = haul_profile(design, plan.side)
        keep = (kx >= x0) & (kx <= x1)
        xi = np.concatenate([[x0], kx[keep], [x1]])
        zs = np.interp(xi, kx, kz) + SENSOR_HEIGHT
        xi, idx = np.unique(np.round(xi, 6), return_index=True)
        zs = zs[idx]
    xy = design.xy(xi, np.full(len(xi), y))
    pts = np.column_stack([xy, zs])
    return pts[::-1] if plan.reverse else pts


def segments(polyline: np.ndarray, speed: float) -> list[Trajectory]:
    return [
        Trajectory(polyline[i], polyline[i + 1], speed)
        for i in range(len(polyline) - 1)
        if np.linalg.norm(polyline[i + 1] - polyline[i]) > 0.5
    ]


@dataclass(frozen=True)
class ScannedPass:
    plan: PassPlan
    polyline: np.ndarray  # (K, 3) knots, design frame
    points: np.ndarray  # (N, 3) design frame
    categories: np.ndarray  # (N,) uint8
    noise: float
    azimuth_steps: int


def scan_date(
    design: Design, scene: SiteScene, state: SiteDate, codes: dict[str, int], points_per_epoch: int
) -> list[ScannedPass]:
    """Ray cast every pass of the date; the epoch's points split evenly over its passes."""
    p = design.params
    rays = RayScene(scene, codes=codes)
    n_pass = len(state.passes)
    per_pass = [points_per_epoch // n_pass + (1 if k < points_per_epoch % n_pass else 0) for k in range(n_pass)]
    noisy = int(stream(p.seed, P_PASS_POINTS, state.index, 99).integers(n_pass)) if p.noisy_pass else -1
    out = []
    for k, (plan, n) in enumerate(zip(state.passes, per_pass)):
        base = ScannerConfig(range_sigma=p.noise, outlier_share=p.outlier_share, speed_mps=6.0 * plan.speed)
        if k == noisy:
            base = replace(base, range_sigma=min(MAX_NOISE, p.noise * NOISY_PASS_FACTOR))
        poly = pass_polyline(design, plan, state.acws)
        trajs = segments(poly, base.speed_mps)
        cfg = plan_azimuth_steps(
            rays, trajs, base, max(1, n // len(trajs)), stream(p.seed, P_PASS_POINTS, state.index, k)
        )
        pts, cats = _cast(rays, trajs, cfg, stream(p.seed, P_PASS_POINTS, state.index, 10 + k))
        if len(pts) < n:  # the pilot under-estimated the returns: once more, denser
            cfg = replace(cfg, azimuth_steps=int(np.ceil(cfg.azimuth_steps * 1.1 * n / max(len(pts), 1))))
            pts, cats = _cast(rays, trajs, cfg, stream(p.seed, P_PASS_POINTS, state.index, 20 + k))
        if len(pts) > n:
            sel = np.sort(stream(p.seed, P_PASS_POINTS, state.index, 30 + k).choice(len(pts), size=n, replace=False))
            pts, cats = pts[sel], cats[sel]
        out.append(ScannedPass(plan, poly, pts, cats, float(cfg.range_sigma), int(cfg.azimuth_steps)))
    return out


def _cast(rays: RayScene, trajs: list[Trajectory], cfg: ScannerConfig, rng: np.random.Generator):
    pts, cats = [], []
    for traj in trajs:
        a, b = simulate_pass(rays, traj, cfg, rng)
        pts.append(a)
        cats.append(b)
    return np.vstack(pts), np.concatenate(cats)


def stations(design: Design, state: SiteDate, spacing: float = 3.0) -> np.ndarray:
    """Sensor positions (K, 3) every ``spacing`` metres along the date's passes (for the truth's visibility)."""
    out = []
    for plan in state.passes:
        poly = pass_polyline(design, plan, state.acws)
        for a, b in zip(poly[:-1], poly[1:]):
            n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
            t = np.arange(n)[:, None] / n
            out.append(a + t * (b - a))
        out.append(poly[-1:])
    return np.vstack(out)
