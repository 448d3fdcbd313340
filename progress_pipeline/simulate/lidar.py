"""A spinning 64-beam mobile lidar (Velodyne HDL-64E-like, as on the Topcon IP-S2 of SPR 811), ray cast
against the scene with open3d's RaycastingScene.

Model: the sensor sits ``sensor_height`` above the road on a vehicle driving a straight line at constant
speed; the head spins at ``rotation_hz``; each revolution fires every beam at ``azimuth_steps`` azimuths
(with a per-revolution phase offset, since the head is not synchronised with the vehicle), each ray starting
at the sensor's position at its firing time. A return is the first surface hit within range, with
Gaussian range noise along the ray; a small share are outliers (early returns from dust or edges, late
returns from multipath); grazing returns are dropped progressively; the water surface of the creek gives no
return. Rays are cast in the design frame relative to the bridge (float32 is exact enough there); the
georeferencing (float64) happens afterwards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import open3d as o3d
import open3d.core as o3c

from .bridge import ELEMENT_NAMES
from .scene import CLUTTER_CATEGORIES, Scene

# Per-point hit category codes (written to truth/, never to the scans).
CATEGORY_CODES: dict[str, int] = {name: i + 1 for i, name in enumerate(ELEMENT_NAMES)}
CATEGORY_CODES.update(
    {"formwork": 20, "terrain": 21, "fill": 22, "road": 23, "vehicle": 24, "railing": 25, "outlier": 30}
)
CATEGORY_NAMES: dict[int, str] = {v: k for k, v in CATEGORY_CODES.items()}
assert set(CLUTTER_CATEGORIES) <= set(CATEGORY_CODES)

_RAYS_PER_CHUNK = 2_000_000


@dataclass(frozen=True)
class ScannerConfig:
    beams: int = 64
    elevation_max_deg: float = 2.0
    elevation_min_deg: float = -24.8
    sensor_height: float = 2.0  # above the road surface
    range_sigma: float = 0.035  # 1 sigma range noise, metres (report: 3-4 cm)
    outlier_share: float = 0.005
    min_range: float = 1.5
    max_range: float = 100.0
    rotation_hz: float = 10.0
    speed_mps: float = 6.0
    azimuth_steps: int = 360  # per revolution and beam; derived from the point budget by plan_azimuth_steps
    grazing_cos: float = 0.10  # returns with |cos(incidence)| below this are kept with probability cos/grazing_cos

    def elevations_deg(self) -> np.ndarray:
        """Beam elevation angles: the HDL-64E's two blocks (upper +2 .. -8.33 deg, lower -8.83 .. -24.8 deg)."""
        if self.beams == 64 and self.elevation_max_deg == 2.0 and self.elevation_min_deg == -24.8:
            return np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.8, 32)])
        return np.linspace(self.elevation_max_deg, self.elevation_min_deg, self.beams)


@dataclass(frozen=True)
class Trajectory:
    """A straight drive at constant speed; ``start`` is the sensor position (design frame) at t = 0."""

    start: np.ndarray  # (3,)
    end: np.ndarray  # (3,)
    speed: float

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.end - self.start))

    @property
    def direction(self) -> np.ndarray:
        return (self.end - self.start) / self.length

    @property
    def duration(self) -> float:
        return self.length / self.speed

    def positions(self, t: np.ndarray) -> np.ndarray:
        return self.start + np.asarray(t, dtype=np.float64)[..., None] * self.speed * self.direction

    def revolutions(self, rotation_hz: float) -> int:
        return max(1, int(math.ceil(self.duration * rotation_hz)))


def lane_trajectory(x_from: float, x_to: float, y: float, z: float, speed: float, tan_skew: float = 0.0) -> Trajectory:
    """Straight line along the bridge axis at lateral offset y (design frame); x are skew coordinates."""
    start = np.array([x_from + y * tan_skew, y, z])
    end = np.array([x_to + y * tan_skew, y, z])
    return Trajectory(start, end, speed)


class RayScene:
    """open3d RaycastingScene over a Scene, with the category code of every geometry."""

    def __init__(self, scene: Scene, codes: dict[str, int] | None = None):
        """``codes``: category name -> hit code (default CATEGORY_CODES; the bridge family names its own
        elements, and keeps the clutter codes, so that the ground, water and outlier tests still apply)."""
        self.scene = scene
        codes_of = CATEGORY_CODES if codes is None else codes
        self._rs = o3d.t.geometry.RaycastingScene()
        codes = []
        for m in scene.meshes:
            if len(m.faces) == 0:
                continue
            mesh = o3d.t.geometry.TriangleMesh()
            mesh.vertex.positions = o3c.Tensor(np.ascontiguousarray(m.vertices, dtype=np.float32))
            mesh.triangle.indices = o3c.Tensor(np.ascontiguousarray(m.faces, dtype=np.int32))
            gid = self._rs.add_triangles(mesh)
            assert gid == len(codes)
            codes.append(codes_of[m.category])
        self.codes = np.array(codes + [0], dtype=np.uint8)  # index -1 / invalid -> 0

    def cast(self, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t_hit (N,) float32 inf for misses, category (N,) uint8, primitive normal (N, 3) float32)."""
        out = self._rs.cast_rays(o3c.Tensor(np.ascontiguousarray(rays, dtype=np.float32)))
        t = out["t_hit"].numpy()
        gid = out["geometry_ids"].numpy().astype(np.int64)
        gid = np.where((gid >= 0) & (gid < len(self.codes) - 1), gid, len(self.codes) - 1)
        return t, self.codes[gid], out["primitive_normals"].numpy()


def _ray_batch(traj: Trajectory, cfg: ScannerConfig, revs: np.ndarray, n_az: int, elev: np.ndarray):
    """Origins (N, 3) and unit directions (N, 3) float64 for revolutions ``revs``; order rev, azimuth, beam."""
    nb = len(elev)
    a = np.arange(n_az)
    phase = np.mod(revs * 0.6180339887498949, 1.0)  # golden-ratio phase per revolution
    frac = (a[None, :] + phase[:, None]) / n_az  # (R, A) fraction of a revolution
    t = (revs[:, None] + frac) / cfg.rotation_hz
    heading = math.atan2(traj.direction[1], traj.direction[0])
    az = heading + 2 * np.pi * frac
    origins = traj.positions(t)  # (R, A, 3)
    el = np.radians(elev)
    ce, se = np.cos(el), np.sin(el)
    d = np.empty((len(revs), n_az, nb, 3))
    d[..., 0] = np.cos(az)[..., None] * ce
    d[..., 1] = np.sin(az)[..., None] * ce
    d[..., 2] = se
    o = np.broadcast_to(origins[:, :, None, :], d.shape)
    return o.reshape(-1, 3), d.reshape(-1, 3)


def simulate_pass(
    scene: Scene | RayScene,
    trajectory: Trajectory,
    cfg: ScannerConfig,
    rng: np.random.Generator,
    max_points: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One drive past the site: (points (N, 3) float64 design frame, hit category codes (N,) uint8).

    Points are in acquisition order. ``max_points`` caps the count by dropping returns at random.
    Pass a RayScene to reuse its acceleration structure across passes.
    """
    rays_scene = scene if isinstance(scene, RayScene) else RayScene(scene)
    scene = rays_scene.scene
    elev = cfg.elevations_deg()
    n_rev = trajectory.revolutions(cfg.rotation_hz)
    per_rev = cfg.azimuth_steps * len(elev)
    step = max(1, _RAYS_PER_CHUNK // per_rev)
    pts_parts, cat_parts = [], []
    for r0 in range(0, n_rev, step):
        revs = np.arange(r0, min(n_rev, r0 + step))
        o, d = _ray_batch(trajectory, cfg, revs, cfg.azimuth_steps, elev)
        rays = np.hstack([o, d]).astype(np.float32)
        t, cat, normal = rays_scene.cast(rays)
        hit = np.isfinite(t) & (t >= cfg.min_range) & (t <= cfg.max_range)
        idx = np.flatnonzero(hit)
        t = t[idx].astype(np.float64)
        cat = cat[idx]
        o, d = o[idx], d[idx]
        cosi = np.abs(np.einsum("ij,ij->i", normal[idx].astype(np.float64), d))
        u = rng.random(len(idx))
        keep = u * cfg.grazing_cos < cosi
        p_true = o + t[:, None] * d
        ground = (cat == CATEGORY_CODES["terrain"]) | (cat == CATEGORY_CODES["fill"])
        keep &= ~(ground & (p_true[:, 2] < scene.water_z))
        keep &= scene.crop.contains(scene.layout, p_true)
        o, d, t, cat = o[keep], d[keep], t[keep], cat[keep]
        r = t + rng.normal(0.0, cfg.range_sigma, len(t)) if cfg.range_sigma > 0 else t.copy()
        if cfg.outlier_share > 0 and len(t):
            out = rng.random(len(t)) < cfg.outlier_share
            n_out = int(out.sum())
            early = rng.random(n_out) < 0.5
            r_out = np.where(early, t[out] * rng.uniform(0.2, 0.95, n_out), t[out] + rng.uniform(0.3, 4.0, n_out))
            r[out] = r_out
            cat = cat.copy()
            cat[out] = CATEGORY_CODES["outlier"]
        pts_parts.append(o + r[:, None] * d)
        cat_parts.append(cat)
    points = np.vstack(pts_parts) if pts_parts else np.zeros((0, 3))
    cats = np.concatenate(cat_parts) if cat_parts else np.zeros(0, dtype=np.uint8)
    if max_points is not None and len(points) > max_points:
        sel = np.sort(rng.choice(len(points), size=max_points, replace=False))
        points, cats = points[sel], cats[sel]
    return points, cats


def plan_azimuth_steps(
    rays_scene: RayScene,
    trajectories: list[Trajectory],
    cfg: ScannerConfig,
    points_per_pass: int,
    rng: np.random.Generator,
    margin: float = 1.08,
) -> ScannerConfig:
    """Choose azimuth steps per revolution so that each pass yields about ``points_per_pass`` points
    (a little more, so that the cap in simulate_pass makes the counts exact)."""
    pilot = replace(cfg, azimuth_steps=24, outlier_share=0.0)
    rays = returns = 0
    for traj in trajectories:
        pts, _ = simulate_pass(rays_scene, traj, pilot, rng)
        rays += traj.revolutions(cfg.rotation_hz) * pilot.azimuth_steps * cfg.beams
        returns += len(pts)
    share = max(returns / max(rays, 1), 1e-4)
    n_rays_per_pass = rays / len(trajectories) / pilot.azimuth_steps  # rays per azimuth step
    n_az = int(math.ceil(margin * points_per_pass / (share * n_rays_per_pass)))
    return replace(cfg, azimuth_steps=max(8, n_az))
