"""Ground of a family site on a date: natural ground, the finished earthwork (approach embankments retained
between the wingwalls, free 2H:1V fill and 1.5H:1V cut slopes beyond them, clearance under the spans),
haul roads beside the bridge for the scanner, and the date's pits, sub-grade and fill on approach slabs.

The ground is a height field on a grid aligned with the skew; a triangle is "terrain" where the ground is
natural and "fill" where earthwork changed it (as the demo's scene).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scene import SceneMesh, _polygon_distance, _segment_distance, ground_meshes
from .design import WINGWALL_TOP, Design, clipped_parts, footprint, wingwall_quad
from .ground import natural_ground, valley_floor, water_level
from .sequence import Sequence

SHOULDER_Z = -0.15  # embankment shoulder beside the road and the approach slabs
FILL_SLOPE, CUT_SLOPE = 2.0, 1.5  # horizontal per vertical
HAUL_HALF_WIDTH = 2.5  # m
HAUL_GRADE = 0.12  # steepest grade of a haul road
HAUL_SIDE_SLOPE = 1.5
PIT_MARGIN, PIT_SLOPE = 1.0, 1.5  # working room around a footing, shored slope (vertical per horizontal)
UNDER_SPAN_CLEARANCE = 0.3
CROP_BEYOND = 20.0  # the delivered scans reach this far beyond the approach slabs
FINE, COARSE = 0.25, 1.0  # terrain grid, m


@dataclass(frozen=True)
class SiteCrop:
    """The area the delivered scans are clipped to: xi and y ranges (the lidar calls ``contains``)."""

    xi: tuple[float, float]
    y: tuple[float, float]

    def contains(self, design: Design, points: np.ndarray) -> np.ndarray:
        xi = design.xi(points[:, 0], points[:, 1])
        y = points[:, 1]
        return (xi >= self.xi[0]) & (xi <= self.xi[1]) & (y >= self.y[0]) & (y <= self.y[1])


def wing_reach(design: Design) -> float:
    """How far the wingwalls reach beyond the deck edges (plan, across)."""
    p = design.params
    if p.wingwalls == "none":
        return p.abutment_overhang
    q = wingwall_quad(p, "start", "R")
    return float(-q[:, 1].min())


def side_road_y(design: Design, side: str) -> float:
    reach = wing_reach(design) + HAUL_HALF_WIDTH + design.params.side_offset
    return design.width + reach if side == "L" else -reach


def site_crop(design: Design) -> SiteCrop:
    p = design.params
    far = p.abutment_back + p.approach_length + CROP_BEYOND
    lo, hi = -12.0, design.width + 12.0
    for side in p.side_roads:
        y = side_road_y(design, side)
        lo, hi = min(lo, y - 8.0), max(hi, y + 8.0)
    return SiteCrop(xi=(-far, design.length + far), y=(lo, hi))


def haul_profile(design: Design, side: str) -> tuple[np.ndarray, np.ndarray]:
    """Knots (xi, z) of a haul road's surface: at the natural ground far off, down ramps no steeper than
    HAUL_GRADE from the abutment fronts into the valley, across its floor (and the channel, on a culvert)."""
    p = design.params
    y = side_road_y(design, side)
    crop = site_crop(design)
    x0, x1 = crop.xi[0] - 40.0, crop.xi[1] + 40.0
    z_fs = float(natural_ground(p, [-p.abutment_back - p.approach_length - 10.0], [y])[0])
    z_fe = float(natural_ground(p, [design.length + p.abutment_back + p.approach_length + 10.0], [y])[0])
    z_low = max(valley_floor(p), water_level(p) + 0.5) + 0.4
    a, b = p.abutment_seat, design.length - p.abutment_seat

    def z(xi):  # down from either end, never below the valley crossing
        xi = np.asarray(xi, dtype=np.float64)
        ramp = np.maximum(z_fs - HAUL_GRADE * np.maximum(0.0, xi - a), z_fe - HAUL_GRADE * np.maximum(0.0, b - xi))
        return np.maximum(min(z_low, z_fs, z_fe), ramp)

    knots = [x0, a, b, x1, a + (z_fs - z_low) / HAUL_GRADE, b - (z_fe - z_low) / HAUL_GRADE]
    knots.append((z_fs - z_fe + HAUL_GRADE * (a + b)) / (2 * HAUL_GRADE))
    xs = np.unique(np.clip(np.round(knots, 6), x0, x1))
    return xs, z(xs)


def _retained(design: Design, end: str) -> tuple[np.ndarray, list[str | None]]:
    """Plan polygon of an approach embankment behind an abutment, and per edge the wall that retains it
    (None: a free fill slope)."""
    p = design.params
    far = 500.0 if end == "end" else -500.0
    letter = design.end_letter(end)
    abutment = f"Abutment_{letter}"
    if p.wingwalls == "none":
        xi0 = -p.abutment_back if end == "start" else design.length + p.abutment_back
        y0, y1 = -p.abutment_overhang, design.width + p.abutment_overhang
        a, b = design.xy(xi0, y0), design.xy(xi0, y1)
        poly = np.array([a, a + [far, 0.0], b + [far, 0.0], b])
        return poly, [None, None, None, abutment]
    r = wingwall_quad(p, end, "R")
    w = wingwall_quad(p, end, "L")
    poly = np.array([r[0], r[1], r[1] + [far, 0.0], w[1] + [far, 0.0], w[1], w[0]])
    return poly, [f"Wingwall_{letter}R", None, None, None, f"Wingwall_{letter}L", abutment]


def _behind_walls(design: Design, xy: np.ndarray, standing: set[str] | None) -> np.ndarray:
    """The backfill behind each standing wingwall meets its (falling) top a little below it and rises inwards
    at the fill slope: it never spills over the wall."""
    p = design.params
    cap = np.full(len(xy), np.inf)
    for el in design.of_kind("wingwall"):
        if standing is not None and el.name not in standing:
            continue
        q = wingwall_quad(p, el.end, el.side)
        a, b = q[0], q[1]
        ab = b - a
        t = np.clip(((xy - a) @ ab) / (ab @ ab), 0.0, 1.0)
        top = WINGWALL_TOP - p.wingwall_top_drop * t - p.backfill_below_wall_top
        cap = np.minimum(cap, top + np.linalg.norm(xy - (a + t[:, None] * ab), axis=1) / FILL_SLOPE)
    return cap


def formation(design: Design, xy: np.ndarray, standing: set[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(finished ground, natural ground) at plan points (N, 2). ``standing``: the walls that retain the fill
    (default every wall: the finished site); where a wall is not standing the fill ends in a free slope."""
    p = design.params
    x, y = xy[:, 0], xy[:, 1]
    xi = design.xi(x, y)
    h_nat = natural_ground(p, xi, y)
    inside = np.zeros(len(xy), dtype=bool)
    d_free = np.full(len(xy), np.inf)
    for end in ("start", "end"):
        poly, walls = _retained(design, end)
        inside |= _polygon_distance(xy, poly) == 0
        for i, wall in enumerate(walls):
            if wall is None or (standing is not None and wall not in standing):
                d_free = np.minimum(d_free, _segment_distance(xy, poly[i], poly[(i + 1) % len(poly)]))
    crest = np.where((y >= 0) & (y <= p.width), -p.approach_thickness, SHOULDER_Z)
    crest = np.minimum(crest, _behind_walls(design, xy, standing))
    sloped = np.clip(h_nat, SHOULDER_Z - d_free / FILL_SLOPE, SHOULDER_Z + d_free / CUT_SLOPE)
    h = np.where(inside, crest, sloped)
    under = (xi >= 0) & (xi <= design.length) & (y >= -1.0) & (y <= p.width + 1.0)
    h = np.where(under, np.minimum(h, -p.depth - UNDER_SPAN_CLEARANCE), h)
    for side in p.side_roads:
        yc = side_road_y(design, side)
        kx, kz = haul_profile(design, side)
        zh = np.interp(xi, kx, kz)
        d = np.maximum(0.0, np.abs(y - yc) - HAUL_HALF_WIDTH)
        h = np.clip(h, zh - d / HAUL_SIDE_SLOPE, zh + d / HAUL_SIDE_SLOPE)
    return h, h_nat


def _unbuilt_footprint(design: Design, sequence: Sequence, name: str, lo: float) -> np.ndarray | None:
    plan = sequence.plans[name]
    parts = clipped_parts(design.elements[name], np.asarray(plan.vector), lo, 1.0)
    return footprint(parts) if parts else None


def _element_base(design: Design, name: str) -> float:
    return float(min(part.vertices()[:, 2].min() for part in design.elements[name].parts))


class GroundOn:
    """The ground of one day: the formation with that day's pits and the approach slabs' sub-grade or fill
    (their polygons resolved once; calling it on plan points (N, 2) gives (ground, natural ground))."""

    def __init__(self, design: Design, sequence: Sequence, day: float):
        self.design = design
        self.standing = {name for name, plan in sequence.plans.items() if plan.built(day) >= 1.0}
        self.pits: list[tuple[np.ndarray, float]] = []
        for name, (start, end, lo) in sorted(sequence.pits.items()):
            if not (start <= day < end):
                continue
            poly = _unbuilt_footprint(design, sequence, name, lo)
            if poly is not None:
                self.pits.append((poly, _element_base(design, name) - 0.1))
        self.fills: list[tuple[np.ndarray, float]] = []
        for name in sorted(sequence.approach_fill):
            built = sequence.plans[name].built(day)
            below = fill_below_top(sequence, name, day)
            if built >= 1.0 or below is None:
                continue
            poly = _unbuilt_footprint(design, sequence, name, built)
            if poly is not None:
                self.fills.append((poly, -below))

    def __call__(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        h, h_nat = formation(self.design, xy, self.standing)
        for poly, target in self.fills:
            d = _polygon_distance(xy, poly)
            h = np.where(d == 0, target, np.where(target > h, np.maximum(h, target - d), np.minimum(h, target + d)))
        for poly, floor in self.pits:  # dug through whatever fill stands there
            h = np.minimum(h, floor + PIT_SLOPE * np.maximum(0.0, _polygon_distance(xy, poly) - PIT_MARGIN))
        return h, h_nat


def ground_on(design: Design, sequence: Sequence, day: float, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ground on ``day``, natural ground) at plan points (N, 2)."""
    return GroundOn(design, sequence, day)(xy)


def fill_below_top(sequence: Sequence, name: str, day: float) -> float | None:
    """How far below an approach slab's design top the ground on its unbuilt part stands on ``day`` (None:
    not placed by a fill state, the sub-grade of the finished earthwork)."""
    for start, end, below_top in sequence.approach_fill.get(name, ()):
        if start <= day < end:
            return below_top
    return None


def _grid_axis(lo: float, hi: float, core: tuple[float, float], breaks) -> np.ndarray:
    parts = [np.arange(lo, core[0], COARSE), np.arange(core[0], core[1], FINE), np.arange(core[1], hi, COARSE), [hi]]
    values = np.concatenate(parts + [np.asarray(breaks, dtype=np.float64)])
    values = np.unique(np.round(values[(values >= lo) & (values <= hi)], 6))
    return values[np.concatenate([[True], np.diff(values) > 0.004])]


def terrain_meshes(design: Design, ground: GroundOn, crop: SiteCrop) -> list[SceneMesh]:
    """The ground as two height-field meshes: "terrain" (natural) and "fill" (earthwork)."""
    p = design.params
    T, W = design.length, design.width
    near = p.abutment_back + p.approach_length + 6.0
    xi_breaks = []
    for v in (-p.approach_length, -p.abutment_back, 0.0, T, T + p.abutment_back, T + p.approach_length):
        xi_breaks += [v - 0.01, v + 0.01]
    y_breaks = []
    for v in (0.0, W, -p.abutment_overhang, W + p.abutment_overhang):
        y_breaks += [v - 0.01, v + 0.01]
    y_core = (-wing_reach(design) - 6.0, W + wing_reach(design) + 6.0)
    for side in p.side_roads:
        yc = side_road_y(design, side)
        y_core = (min(y_core[0], yc - HAUL_HALF_WIDTH - 3.0), max(y_core[1], yc + HAUL_HALF_WIDTH + 3.0))
    xi_ax = _grid_axis(crop.xi[0] - 2, crop.xi[1] + 2, (-near, T + near), xi_breaks)
    y_ax = _grid_axis(crop.y[0] - 2, crop.y[1] + 2, y_core, y_breaks)
    XI, Y = np.meshgrid(xi_ax, y_ax, indexing="ij")
    xy = design.xy(XI.ravel(), Y.ravel())
    h, h_nat = ground(xy)
    return ground_meshes(xy, h, h_nat, len(xi_ax), len(y_ax))
