"""The parametric bridge of a family site: its elements as convex pieces (to clip the as-built state) and as
the closed design mesh a BIM export would give (one shell, or one per piece for girders and bents).

Design frame (local metres, right-handed): x along the axis from the start end, y across (0 .. width is the
deck, y = width is the left edge driving from the start end), z up with the road grade at z = 0; bearing
lines (abutment fronts of the deck ends, pier centre lines) are xi = x - y tan(skew) = constant.

Element names: Abutment_S / _N (the end letters follow the compass: the start end is S, W, N or E as the
axis points north, east, south or west), Pier_1.., Girders_Span_1.., Deck_Span_1.., ApproachSlab_S/_N,
Wingwall_SL/_SR/_NL/_NR, Sidewalk_L/_R, Parapet_L/_R.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import ConvexHull

from ..geometry import ConvexSolid, Mesh, PrismSolid, merge_meshes
from .ground import abutment_toe, bearings, natural_ground
from .params import BridgeParams

KINDS = ("abutment", "wingwall", "pier", "girders", "deck", "approach", "sidewalk", "parapet")
CURB_HEIGHT = 0.20  # vertical lower part of a parapet's traffic face where no sidewalk covers it
WINGWALL_TOP = -0.10  # wingwall top at the abutment
PIER_EMBED = 0.6  # pier bases sit this far below the lowest natural ground under them
GIRDER_END_GAP = 0.05  # girder ends stand this far off the bearing line (and off the abutment's front)


@dataclass(frozen=True)
class Element:
    name: str
    kind: str
    parts: tuple[ConvexSolid, ...]  # convex pieces whose union is the element
    mesh: Mesh  # the design export
    end: str | None = None  # "start" | "end" for abutments, wingwalls, approach slabs
    side: str | None = None  # "L" | "R"
    index: int | None = None  # span or pier number

    @cached_property
    def part_vertices(self) -> tuple[np.ndarray, ...]:
        return tuple(part.vertices() for part in self.parts)

    @cached_property
    def plan_footprint(self) -> np.ndarray:
        """Plan convex hull (K, 2), counter-clockwise."""
        return _hull2d(np.vstack([v[:, :2] for v in self.part_vertices]))


def _hull2d(points: np.ndarray) -> np.ndarray:
    return points[ConvexHull(points).vertices]


@dataclass(frozen=True)
class Design:
    params: BridgeParams
    elements: dict[str, Element]  # sorted by name
    end_letters: tuple[str, str]  # compass letters of the start and the far end

    @property
    def tan_skew(self) -> float:
        return self.params.tan_skew

    @property
    def bearings(self) -> np.ndarray:
        return bearings(self.params)

    @property
    def length(self) -> float:
        return self.params.length

    @property
    def width(self) -> float:
        return self.params.width

    def xi(self, x, y) -> np.ndarray:
        return np.asarray(x, dtype=np.float64) - np.asarray(y, dtype=np.float64) * self.tan_skew

    def xy(self, xi, y) -> np.ndarray:
        xi = np.asarray(xi, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        return np.stack([xi + y * self.tan_skew, y], axis=-1)

    @property
    def center(self) -> np.ndarray:
        """Middle of the deck top (the drift pivot)."""
        return np.array([self.length / 2 + self.width / 2 * self.tan_skew, self.width / 2, 0.0])

    def of_kind(self, kind: str) -> list[Element]:
        return [e for e in self.elements.values() if e.kind == kind]

    def end_letter(self, end: str) -> str:
        return self.end_letters[0 if end == "start" else 1]


def end_letters(bearing_deg: float) -> tuple[str, str]:
    """(start, far end) compass letters for an axis pointing ``bearing_deg`` from grid north."""
    quadrant = int(((bearing_deg % 360.0) + 45.0) // 90.0) % 4
    return (("S", "N"), ("W", "E"), ("N", "S"), ("E", "W"))[quadrant]


def skew_box(t: float, xi: tuple[float, float], y: tuple[float, float], z: tuple[float, float]) -> ConvexSolid:
    """xi[0] <= x - y t <= xi[1], y[0] <= y <= y[1], z[0] <= z <= z[1]."""
    A = [[-1.0, t, 0.0], [1.0, -t, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]
    return ConvexSolid(np.array(A), np.array([-xi[0], xi[1], -y[0], y[1], -z[0], z[1]]))


def _single(parts: tuple[ConvexSolid, ...]) -> Mesh:
    return merge_meshes([part.mesh() for part in parts])


# ------------------------------------------------------------------------------------------ substructure


def abutment_base(p: BridgeParams) -> float:
    """Bottom of the abutments: below the ground at the toe all along them (the cross slope included)."""
    return abutment_toe(p) - p.abutment_embed - abs(p.cross_slope) * (p.width / 2 + p.abutment_overhang)


def wingwall_base(p: BridgeParams) -> float:
    return abutment_base(p) + (p.footing_thickness if p.abutment == "cantilever" else 0.0)


def _abutment(p: BridgeParams, name: str, end: str) -> Element:
    """Seat (L: stem with a bearing seat, backwall up to the approach slab), cantilever (taller, on a footing
    with toe and heel) or stub (shallow, short seat, thick backwall); extruded across the width along the skew."""
    t, T = p.tan_skew, p.length
    s = 1.0 if end == "start" else -1.0  # towards the span
    x0 = 0.0 if end == "start" else T
    base, D, tp = abutment_base(p), p.depth, p.approach_thickness
    back, seat = p.abutment_back, p.abutment_seat
    y_rng = (-p.abutment_overhang, p.width + p.abutment_overhang)

    def xr(a: float, b: float) -> tuple[float, float]:
        lo, hi = sorted((x0 + s * a, x0 + s * b))
        return lo, hi

    if p.abutment == "cantilever":
        ft, toe = p.footing_thickness, p.footing_toe
        heel = 1.2 * toe
        profile = [
            (-back - heel, base),
            (seat + toe, base),
            (seat + toe, base + ft),
            (seat, base + ft),
            (seat, -D),
            (0.0, -D),
            (0.0, -tp),
            (-back, -tp),
            (-back, base + ft),
            (-back - heel, base + ft),
        ]
        parts = (
            skew_box(t, xr(-back - heel, seat + toe), y_rng, (base, base + ft)),
            skew_box(t, xr(-back, seat), y_rng, (base + ft, -D)),
            skew_box(t, xr(-back, 0.0), y_rng, (-D, -tp)),
        )
    else:
        profile = [(-back, base), (seat, base), (seat, -D), (0.0, -D), (0.0, -tp), (-back, -tp)]
        parts = (
            skew_box(t, xr(-back, seat), y_rng, (base, -D)),
            skew_box(t, xr(-back, 0.0), y_rng, (-D, -tp)),
        )
    y0 = y_rng[0]
    pts = np.array([[x0 + s * a + y0 * t, y0, z] for a, z in profile])
    span = y_rng[1] - y_rng[0]
    mesh = PrismSolid(pts, np.array([span * t, span, 0.0])).mesh()
    return Element(name, "abutment", parts, mesh, end=end)


def wingwall_quad(p: BridgeParams, end: str, side: str) -> np.ndarray:
    """Plan quad (4, 2): Q0 the abutment's back corner, Q1 the far inner end, Q2 the far outer end, Q3 where
    the outer face meets the abutment's back plane (so that the wall closes against the abutment)."""
    t = p.tan_skew
    ax = -1.0 if end == "start" else 1.0
    ay = 1.0 if side == "L" else -1.0
    y0 = p.width + p.abutment_overhang if side == "L" else -p.abutment_overhang
    xi0 = -p.abutment_back if end == "start" else p.length + p.abutment_back
    q0 = np.array([xi0 + y0 * t, y0])
    phi = math.radians(p.wingwall_flare_deg)
    u = np.array([ax * math.cos(phi), ay * math.sin(phi)])
    n = np.array([-u[1], u[0]])
    if n[1] * ay < 0:
        n = -n
    q1 = q0 + p.wingwall_length * u
    q2 = q1 + p.wingwall_thickness * n
    xi_of = lambda q: q[0] - q[1] * t  # noqa: E731
    s = (xi0 - xi_of(q2)) / (u[0] - u[1] * t)
    q3 = q2 + s * u
    return np.array([q0, q1, q2, q3])


def _wingwall(p: BridgeParams, name: str, end: str, side: str) -> Element:
    q = wingwall_quad(p, end, side)
    area2 = sum(q[i, 0] * q[(i + 1) % 4, 1] - q[(i + 1) % 4, 0] * q[i, 1] for i in range(4))
    ring = q if area2 > 0 else q[::-1]
    A, b = [], []
    for i in range(4):
        a, c = ring[i], ring[(i + 1) % 4]
        e = c - a
        nrm = np.array([e[1], -e[0], 0.0])  # outward for a counter-clockwise ring
        A.append(nrm)
        b.append(nrm[:2] @ a)
    u = (q[1] - q[0]) / np.linalg.norm(q[1] - q[0])
    g = p.wingwall_top_drop / p.wingwall_length
    A.append([g * u[0], g * u[1], 1.0])  # the top falls towards the far end
    b.append(WINGWALL_TOP + g * (q[0] @ u))
    A.append([0.0, 0.0, 1.0])
    b.append(WINGWALL_TOP)
    A.append([0.0, 0.0, -1.0])
    b.append(-wingwall_base(p))
    solid = ConvexSolid(np.array(A), np.array(b))
    return Element(name, "wingwall", (solid,), solid.mesh(), end=end, side=side)


def _octagonal_column(centre: np.ndarray, radius: float, z: tuple[float, float]) -> ConvexSolid:
    A, b = [], []
    for k in range(8):
        a = k * math.pi / 4 + math.pi / 8
        nrm = np.array([math.cos(a), math.sin(a), 0.0])
        A.append(nrm)
        b.append(radius + nrm[:2] @ centre)
    A += [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]
    b += [z[1], -z[0]]
    return ConvexSolid(np.array(A), np.array(b))


def _pier(p: BridgeParams, k: int) -> Element:
    """Pier k (1-based) on bearing line k: a bent (octagonal columns under a cap beam) or a wall pier, its
    base PIER_EMBED under the lowest natural ground of its footprint."""
    t, W, D = p.tan_skew, p.width, p.depth
    bk = float(bearings(p)[k])
    y0, y1 = p.cap_inset, W - p.cap_inset
    half = (p.cap_width if p.pier == "bent" else p.pier_wall_thickness) / 2
    probe_xi, probe_y = np.meshgrid(np.linspace(bk - half, bk + half, 3), np.linspace(y0, y1, 9))
    base = float(natural_ground(p, probe_xi.ravel(), probe_y.ravel()).min()) - PIER_EMBED
    name = f"Pier_{k}"
    if p.pier == "wall":
        solid = skew_box(t, (bk - half, bk + half), (y0, y1), (base, -D))
        return Element(name, "pier", (solid,), solid.mesh(), index=k)
    cap = skew_box(t, (bk - half, bk + half), (y0, y1), (-D - p.cap_depth, -D))
    r = p.column_diameter / 2
    ys = np.linspace(y0 + 0.5 + r, y1 - 0.5 - r, p.pier_columns)
    columns = tuple(_octagonal_column(np.array([bk + yc * t, yc]), r, (base, -D - p.cap_depth)) for yc in ys)
    parts = (*columns, cap)
    return Element(name, "pier", parts, _single(parts), index=k)


# ------------------------------------------------------------------------------------------ superstructure


def girder_lines(p: BridgeParams) -> np.ndarray:
    edge = 0.6 + p.girder_width / 2
    return np.linspace(edge, p.width - edge, p.girder_count)


def _girders(p: BridgeParams, k: int) -> Element:
    t, b = p.tan_skew, bearings(p)
    lo, hi = b[k - 1] + GIRDER_END_GAP, b[k] - GIRDER_END_GAP
    w = p.girder_width / 2
    parts = tuple(skew_box(t, (lo, hi), (yc - w, yc + w), (-p.depth, -p.deck_thickness)) for yc in girder_lines(p))
    return Element(f"Girders_Span_{k}", "girders", parts, _single(parts), index=k)


def _deck(p: BridgeParams, k: int) -> Element:
    b = bearings(p)
    bottom = -p.deck_thickness if p.superstructure == "girders" else -p.depth
    solid = skew_box(p.tan_skew, (b[k - 1], b[k]), (0.0, p.width), (bottom, 0.0))
    return Element(f"Deck_Span_{k}", "deck", (solid,), solid.mesh(), index=k)


def _approach(p: BridgeParams, name: str, end: str) -> Element:
    T, lp = p.length, p.approach_length
    xi = (-lp, 0.0) if end == "start" else (T, T + lp)
    solid = skew_box(p.tan_skew, xi, (0.0, p.width), (-p.approach_thickness, 0.0))
    return Element(name, "approach", (solid,), solid.mesh(), end=end)


def sidewalk_y(p: BridgeParams, side: str) -> tuple[float, float]:
    if side == "L":
        return p.width - p.parapet_base - p.sidewalk_width, p.width - p.parapet_base
    return p.parapet_base, p.parapet_base + p.sidewalk_width


def parapet_height(p: BridgeParams, side: str) -> float:
    return p.parapet_height + (p.sidewalk_height if side in p.sidewalks else 0.0)


def _sidewalk(p: BridgeParams, side: str) -> Element:
    solid = skew_box(p.tan_skew, (0.0, p.length), sidewalk_y(p, side), (0.0, p.sidewalk_height))
    return Element(f"Sidewalk_{side}", "sidewalk", (solid,), solid.mesh(), side=side)


def _parapet(p: BridgeParams, side: str) -> Element:
    """A vertical curb face (or the sidewalk's height) and a sloped traffic face above it; ends on the skew."""
    t, W = p.tan_skew, p.width
    height = parapet_height(p, side)
    curb = p.sidewalk_height if side in p.sidewalks else CURB_HEIGHT
    k = (p.parapet_base - p.parapet_top) / (height - curb)
    A = [[-1.0, t, 0.0], [1.0, -t, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]
    b = [0.0, p.length, 0.0, height]
    if side == "R":  # distance from the outer edge s = y
        A += [[0.0, 1.0, 0.0], [0.0, 1.0, k], [0.0, -1.0, 0.0]]
        b += [p.parapet_base, p.parapet_base + k * curb, 0.0]
    else:  # s = W - y
        A += [[0.0, -1.0, 0.0], [0.0, -1.0, k], [0.0, 1.0, 0.0]]
        b += [p.parapet_base - W, p.parapet_base - W + k * curb, W]
    solid = ConvexSolid(np.array(A), np.array(b))
    return Element(f"Parapet_{side}", "parapet", (solid,), solid.mesh(), side=side)


def design_bridge(p: BridgeParams) -> Design:
    letters = end_letters(p.bearing_deg)
    out: list[Element] = []
    for end, letter in zip(("start", "end"), letters):
        out.append(_abutment(p, f"Abutment_{letter}", end))
        out.append(_approach(p, f"ApproachSlab_{letter}", end))
        if p.wingwalls != "none":
            for side in ("L", "R"):
                out.append(_wingwall(p, f"Wingwall_{letter}{side}", end, side))
    for k in range(1, len(p.spans)):
        out.append(_pier(p, k))
    for k in range(1, len(p.spans) + 1):
        if p.superstructure == "girders":
            out.append(_girders(p, k))
        out.append(_deck(p, k))
    out += [_sidewalk(p, side) for side in p.sidewalks]
    out += [_parapet(p, side) for side in p.parapets]
    return Design(params=p, elements={e.name: e for e in sorted(out, key=lambda e: e.name)}, end_letters=letters)


# ------------------------------------------------------------------------------------------ clipping


def extent(element: Element, direction: np.ndarray) -> tuple[float, float]:
    """(min, max) of the element along a unit direction."""
    t = np.concatenate([v @ direction for v in element.part_vertices])
    return float(t.min()), float(t.max())


def clipped_parts(element: Element, direction: np.ndarray, lo: float, hi: float) -> list[ConvexSolid]:
    """The pieces of the element between fractions lo .. hi of its extent along ``direction``."""
    if hi - lo <= 1e-6:
        return []
    tmin, tmax = extent(element, direction)
    a, b = tmin + lo * (tmax - tmin), tmin + hi * (tmax - tmin)
    out = []
    for part, vertices in zip(element.parts, element.part_vertices):
        t = vertices @ direction
        if t.max() <= a + 1e-4 or t.min() >= b - 1e-4:
            continue
        solid = part
        if a > t.min() + 1e-6:
            solid = solid.with_halfspace(-direction, -a)
        if b < t.max() - 1e-6:
            solid = solid.with_halfspace(direction, b)
        out.append(solid)
    return out


def footprint(parts: list[ConvexSolid]) -> np.ndarray:
    """Plan convex hull (K, 2), counter-clockwise, of some pieces."""
    return _hull2d(np.vstack([part.vertices()[:, :2] for part in parts]))
