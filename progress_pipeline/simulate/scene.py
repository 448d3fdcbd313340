"""The as-built scene on one scan date, as triangle meshes with a category each, in the design frame.

Categories: an element name (its built part), "formwork", "terrain" (natural ground and the creek),
"fill" (embankment, backfill and the day's earthwork), "road" (approach pavement, and the wearing surface
once paved), "vehicle" (a parked pickup) and "railing" (on finished parapets; not in the design model).

The built part of an element is its design solid clipped at the built fraction along its build direction
(a new closed solid, not a subset of triangles). Terrain is a height field on a grid aligned with the skew,
with breaklines on the element faces, so that it meets element faces without gaps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bridge import (
    ELEMENT_NAMES,
    BridgeLayout,
    abutment_stem,
    element_solids,
    get_layout,
    parapet_height,
    slab,
    wingwall_footprint,
)
from .geometry import Mesh, box, formwork_skins, merge_meshes, mesh_volume
from .timeline import DIRECTION_VECTORS, DIRECTIONS, FORMED_TO_SEAT, SiteState

CLUTTER_CATEGORIES = ("formwork", "terrain", "fill", "road", "vehicle", "railing")
FORM_GAP, FORM_THICKNESS = 0.03, 0.02  # form panel faces 3 and 5 cm outside the concrete face


@dataclass(frozen=True)
class SceneMesh:
    category: str
    vertices: np.ndarray  # (V, 3) float64, design frame
    faces: np.ndarray  # (F, 3) int64


@dataclass(frozen=True)
class Crop:
    """The area the delivered scan is clipped to (as a processed mobile-lidar project would be)."""

    xi: tuple[float, float]  # along the axis, skew coordinate
    y: tuple[float, float]

    def contains(self, layout: BridgeLayout, points: np.ndarray) -> np.ndarray:
        xi = layout.xi(points[:, 0], points[:, 1])
        return (xi >= self.xi[0]) & (xi <= self.xi[1]) & (points[:, 1] >= self.y[0]) & (points[:, 1] <= self.y[1])


@dataclass(frozen=True)
class Scene:
    layout: BridgeLayout
    state: SiteState
    meshes: tuple[SceneMesh, ...]
    crop: Crop
    water_z: float


def default_crop(layout: BridgeLayout) -> Crop:
    a0, a1 = layout.approach_xi
    return Crop(xi=(a0 - 30.0, a1 + 30.0), y=(-25.0, layout.width_m + 25.0))


# ------------------------------------------------------------------------------------------ elements


def built_solid(layout: BridgeLayout, name: str, fraction: float):
    """The element's built part as a solid (None when nothing is built)."""
    if fraction <= 0:
        return None
    solid = element_solids(layout)[name]
    if fraction >= 1:
        return solid
    return solid.clip(DIRECTION_VECTORS[DIRECTIONS[name]], 0.0, fraction)


def built_volume_fraction(layout: BridgeLayout, name: str, fraction: float) -> float:
    part = built_solid(layout, name, fraction)
    if part is None:
        return 0.0
    return mesh_volume(*part.mesh()) / mesh_volume(*element_solids(layout)[name].mesh())


def _element_formwork(layout: BridgeLayout, name: str, fraction: float, reach: float = 1.0) -> list[Mesh]:
    """Form panels around the part not yet cast, from the built fraction up to ``reach`` along the build
    direction (a stop-end form closes the far end of a shorter stretch)."""
    solid = abutment_stem(layout, name) if name in FORMED_TO_SEAT else element_solids(layout)[name]
    direction = DIRECTIONS[name]
    d = np.asarray(DIRECTION_VECTORS[direction], dtype=np.float64)
    if direction == "lifts":  # wall forms stand full height, set before the first lift
        v, f = solid.mesh()
        return formwork_skins(v, f, gap=FORM_GAP, thickness=FORM_THICKNESS)
    if fraction >= reach:
        return []
    formed = solid if fraction <= 0 and reach >= 1 else solid.clip(d, max(fraction, 0.0), reach)
    v, f = formed.mesh()
    if fraction <= 0:
        return formwork_skins(v, f, gap=FORM_GAP, thickness=FORM_THICKNESS)
    t = solid.vertices() @ d
    t_joint = t.min() + fraction * (t.max() - t.min())
    return formwork_skins(v, f, gap=FORM_GAP, thickness=FORM_THICKNESS, exclude_normal=-d, exclude_offset=-t_joint)


# ------------------------------------------------------------------------------------------ terrain


def _polygon_distance(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Distance (N,) from plan points to a polygon (0 inside)."""
    px, py = points[:, 0], points[:, 1]
    inside = np.zeros(len(points), dtype=bool)
    dist = np.full(len(points), np.inf)
    k = len(polygon)
    for i in range(k):
        a, b = polygon[i], polygon[(i + 1) % k]
        # crossing number
        cond = (a[1] > py) != (b[1] > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xcross = a[0] + (py - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
        inside ^= cond & (px < xcross)
        dist = np.minimum(dist, _segment_distance(points, a, b))
    dist[inside] = 0.0
    return dist


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((points - a) @ ab) / max(ab @ ab, 1e-12), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def _quad(layout: BridgeLayout, xi: tuple[float, float], y: tuple[float, float]) -> np.ndarray:
    """Plan polygon of a skew-aligned rectangle."""
    corners = [(xi[0], y[0]), (xi[1], y[0]), (xi[1], y[1]), (xi[0], y[1])]
    return np.array([layout.xy(a, b) for a, b in corners])


APPROACH_REBUILT = 10.0  # m of the southbound approach roadway rebuilt beyond each end panel (Table 5.1, 6/22)
SUBGRADE_MARGIN = 1.0  # m of working room graded with the subgrade beyond a west end panel's edge


def _rebuilt_approach_xi(layout: BridgeLayout, north: bool) -> tuple[float, float]:
    """The end panel's footprint and the length of approach roadway rebuilt to meet it (skew coordinate)."""
    lo, hi = layout.end_panel_xi(north)
    return (lo, hi + APPROACH_REBUILT) if north else (lo - APPROACH_REBUILT, hi)


def _retained_fill(layout: BridgeLayout, north: bool) -> tuple[np.ndarray, list[bool]]:
    """Plan polygon of an approach embankment held by the abutment and its two wingwalls, and per edge
    whether it is retained by a wall (True) or ends in a free fill slope (False)."""
    end = "N" if north else "S"
    r = wingwall_footprint(layout, f"Wingwall_{end}R")
    w = wingwall_footprint(layout, f"Wingwall_{end}L")
    far = 500.0 if north else -500.0
    poly = np.array([r[0], r[1], r[1] + [far, 0.0], w[1] + [far, 0.0], w[1], w[0]])
    retained = [True, False, False, False, True, True]
    return poly, retained


def _grid_axis(lo: float, hi: float, core: tuple[float, float], fine: float, coarse: float, breaks) -> np.ndarray:
    parts = [np.arange(lo, core[0], coarse), np.arange(core[0], core[1], fine), np.arange(core[1], hi, coarse), [hi]]
    values = np.concatenate(parts + [np.asarray(breaks, dtype=np.float64)])
    values = values[(values >= lo) & (values <= hi)]
    values = np.unique(np.round(values, 6))
    keep = np.concatenate([[True], np.diff(values) > 0.004])
    return values[keep]


def _natural_ground(layout: BridgeLayout, xi: np.ndarray, x: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    """Natural ground with the creek valley running under the span (along the skew)."""
    L = layout
    c = L.length_m / 2
    a = np.abs(xi - c)
    a_front = c - L.abutment_seat
    a_bank = min(L.creek_bed_half_width, a_front - 2.0)
    a_back = c + L.abutment_back + 1.5
    h = np.full_like(a, L.ground_z)
    bank = (a > a_bank) & (a <= a_front)
    h[a <= a_bank] = L.creek_bed_z
    h[bank] = L.creek_bed_z + (L.creek_toe_z - L.creek_bed_z) * ((a[bank] - a_bank) / (a_front - a_bank)) ** 0.7
    toe = (a > a_front) & (a <= a_back)
    h[toe] = L.creek_toe_z + (L.ground_z - L.creek_toe_z) * (a[toe] - a_front) / (a_back - a_front)
    rng = np.random.default_rng([int(seed), 7001])
    ph = rng.uniform(0, 2 * np.pi, 4)
    wobble = 0.12 * np.sin(x / 7.3 + ph[0]) * np.cos(y / 5.9 + ph[1]) + 0.06 * np.sin(x / 2.9 + y / 3.7 + ph[2])
    far = np.clip((a - a_back) / 4.0, 0.0, 1.0)
    return h + wobble * far


def terrain_heights(layout: BridgeLayout, state: SiteState, xy: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(height of the ground on this date, natural-ground height) at plan points (N, 2)."""
    L = layout
    x, y = xy[:, 0], xy[:, 1]
    xi = L.xi(x, y)
    W, tp = L.width_m, L.end_panel_thickness
    h_nat = _natural_ground(L, xi, x, y, seed)

    # approach embankments between the wingwalls, free fill slopes (2H:1V) beyond the wall ends
    inside = np.zeros(len(xy), dtype=bool)
    d_free = np.full(len(xy), np.inf)
    for north in (False, True):
        poly, retained = _retained_fill(L, north)
        inside |= _polygon_distance(xy, poly) == 0
        for i, wall in enumerate(retained):
            if not wall:
                d_free = np.minimum(d_free, _segment_distance(xy, poly[i], poly[(i + 1) % len(poly)]))
    under_road = (y >= 0) & (y <= W)
    crest = np.where(under_road, -tp, L.shoulder_z)
    h = np.where(inside, crest, np.maximum(h_nat, L.shoulder_z - 0.5 * d_free))

    ab = {"N": state.built["Abutment_N"], "S": state.built["Abutment_S"]}
    oh = L.abutment_overhang
    for work in state.earthwork:
        for end in ("S", "N"):
            north = end == "N"
            if work in ("sb_subgrade_cut", "sb_subgrade"):
                # the west end-panel footprint, the southbound approach being rebuilt to meet it and a working
                # margin beside the slab's west edge: cut below the slab's subgrade, then graded to it (the
                # slab's bottom face)
                f = state.built[f"BridgeEndPanel_{end}"]
                poly = _quad(L, _rebuilt_approach_xi(L, north), (f * W + 0.1, W + SUBGRADE_MARGIN))
                level = -(tp + 0.25) if work == "sb_subgrade_cut" else -tp
                h = np.minimum(h, level + 1.0 * _polygon_distance(xy, poly))
            elif work == "sb_excavation":
                y_joint = -oh + ab[end] * (W + 2 * oh)
                # shored (steep) cuts: 2 m down per metre out
                xr = (
                    (L.length_m - L.abutment_seat - 0.5, L.length_m + L.abutment_back + 0.6)
                    if north
                    else (-L.abutment_back - 0.6, L.abutment_seat + 0.5)
                )
                pit = _quad(L, xr, (y_joint + 0.3, W + oh + 0.8))
                h = np.minimum(h, L.creek_toe_z + 2.0 * _polygon_distance(xy, pit))
                wall = wingwall_footprint(L, f"Wingwall_{end}L")
                h = np.minimum(h, L.creek_toe_z + 2.0 * np.maximum(0.0, _polygon_distance(xy, wall) - 0.8))
    return h, h_nat


def terrain_meshes(layout: BridgeLayout, state: SiteState, crop: Crop, seed: int) -> list[SceneMesh]:
    """Ground as two height-field meshes: "terrain" (natural) and "fill" (embankment and earthwork)."""
    L = layout
    W = L.width_m
    a0, a1 = L.approach_xi
    xi_breaks = []
    for v in (
        a0,
        -L.abutment_back,
        0.0,
        L.abutment_seat,
        L.length_m - L.abutment_seat,
        L.length_m,
        L.length_m + L.abutment_back,
        a1,
    ):
        xi_breaks += [v - 0.01, v + 0.01]
    y_breaks = []
    for v in (0.0, W, -L.abutment_overhang, W + L.abutment_overhang):
        y_breaks += [v - 0.01, v + 0.01]
    core = (a0 - APPROACH_REBUILT - 4.0, a1 + APPROACH_REBUILT + 4.0)
    xi_ax = _grid_axis(crop.xi[0] - 2, crop.xi[1] + 2, core, 0.2, 1.0, xi_breaks)
    y_ax = _grid_axis(crop.y[0] - 2, crop.y[1] + 2, (-12.0, W + 12.0), 0.2, 1.0, y_breaks)
    XI, Y = np.meshgrid(xi_ax, y_ax, indexing="ij")
    xy = L.xy(XI.ravel(), Y.ravel())
    h, h_nat = terrain_heights(L, state, xy, seed)
    return ground_meshes(xy, h, h_nat, len(xi_ax), len(y_ax))


# ------------------------------------------------------------------------------------------ clutter


def _road(layout: BridgeLayout, state: SiteState, crop: Crop) -> list[Mesh]:
    """The approach roadway beyond the end panels (and the wearing surface once paved). While the southbound
    approach is being rebuilt ("sb_approach_cut"), its west half next to the end panels is not there: only
    the northbound half, up to the end panel's stage joint, carries traffic."""
    L = layout
    W, tp = L.width_m, L.end_panel_thickness
    a0, a1 = L.approach_xi
    top = L.acws_thickness if state.acws else 0.0
    if "sb_approach_cut" in state.earthwork:
        parts = [
            slab(L, (crop.xi[0] - 2, a0 - APPROACH_REBUILT), (0.0, W), (-tp, top)),
            slab(L, (a0 - APPROACH_REBUILT, a0), (0.0, state.built["BridgeEndPanel_S"] * W), (-tp, top)),
            slab(L, (a1, a1 + APPROACH_REBUILT), (0.0, state.built["BridgeEndPanel_N"] * W), (-tp, top)),
            slab(L, (a1 + APPROACH_REBUILT, crop.xi[1] + 2), (0.0, W), (-tp, top)),
        ]
    else:
        parts = [
            slab(L, (crop.xi[0] - 2, a0), (0.0, W), (-tp, top)),
            slab(L, (a1, crop.xi[1] + 2), (0.0, W), (-tp, top)),
        ]
    if state.acws and top > 0:
        y_sw0, _ = L.sidewalk_y
        parts += [
            slab(L, (a0, 0.0), (0.0, W), (0.0, top)),  # end panel and backwall top
            slab(L, (L.length_m, a1), (0.0, W), (0.0, top)),
            slab(L, (0.0, L.length_m), (L.parapet_base, y_sw0), (0.0, top)),
        ]
    return [p.mesh() for p in parts]


def vehicle_spot(layout: BridgeLayout, spot: str) -> tuple[float, float]:
    """Plan centre (x, y) of the parked pickup."""
    L = layout
    y = L.width_m - 2.3
    lo, hi = L.end_panel_xi(north=False)
    if spot == "sb_work_zone":  # on the west end-panel site at the south end, in front of Wingwall_SL
        return tuple(L.xy((lo + hi) / 2 - 0.4, y))
    if spot == "sb_approach":  # on the southbound lane of the south approach
        return tuple(L.xy(lo - 6.0, y))
    raise ValueError(f"unknown vehicle spot {spot!r}")


def _vehicle(layout: BridgeLayout, state: SiteState, seed: int) -> list[Mesh]:
    """A pickup (wheels, bed, cab), 5.6 m x 2.0 m x 1.9 m, standing on the ground or road at its spot."""
    if state.vehicle is None:
        return []
    cx, cy = vehicle_spot(layout, state.vehicle)
    h_ground, _ = terrain_heights(layout, state, np.array([[cx, cy]]), seed)
    z0 = layout.acws_thickness if state.acws else 0.0
    a0, a1 = layout.approach_xi
    if a0 < layout.xi(cx, cy) < a1:
        z0 = float(h_ground[0])  # parked on the site, not on the road
    lo = np.array([cx - 2.8, cy - 1.0, z0])
    parts = [box(lo + [0.0, 0.0, 0.5], lo + [5.6, 2.0, 1.2]), box(lo + [3.0, 0.05, 1.2], lo + [5.2, 1.95, 1.9])]
    for wx in (0.6, 4.3):
        for wy in (0.0, 1.7):
            parts.append(box(lo + [wx, wy, 0.0], lo + [wx + 0.75, wy + 0.3, 0.75]))
    return [p.mesh() for p in parts]


def _railing(layout: BridgeLayout, name: str) -> list[Mesh]:
    """Posts every 2.4 m and a top rail on a parapet's top face (not part of the design model)."""
    L = layout
    h = parapet_height(L, name)
    yc = L.parapet_top / 2 if name == "Parapet_E" else L.width_m - L.parapet_top / 2
    parts = []
    for xi in np.arange(0.6, L.length_m - 0.5, 2.4):
        x, y = L.xy(xi, yc)
        parts.append(box([x - 0.075, y - 0.05, h], [x + 0.075, y + 0.05, h + 0.45]))
    parts.append(slab(L, (0.3, L.length_m - 0.3), (yc - 0.05, yc + 0.05), (h + 0.35, h + 0.45)))
    return [p.mesh() for p in parts]


# ------------------------------------------------------------------------------------------ the scene


def build_scene(layout: str | BridgeLayout, state: SiteState, seed: int = 811, crop: Crop | None = None) -> Scene:
    """Everything on site on ``state.date``, in the design frame."""
    L = get_layout(layout)
    crop = crop or default_crop(L)
    meshes: list[SceneMesh] = []
    for name in ELEMENT_NAMES:
        part = built_solid(L, name, state.built[name])
        if part is not None:
            v, f = part.mesh()
            meshes.append(SceneMesh(name, v, f))
    forms = []
    for name in state.formwork:
        forms += _element_formwork(L, name, state.built[name], state.form_reach.get(name, 1.0))
    clutter = {
        "formwork": forms,
        "road": _road(L, state, crop),
        "vehicle": _vehicle(L, state, seed),
        "railing": [m for name in state.railings for m in _railing(L, name)],
    }
    for category, parts in clutter.items():
        if parts:
            v, f = merge_meshes(parts)
            meshes.append(SceneMesh(category, v, f))
    meshes += terrain_meshes(L, state, crop, seed)
    return Scene(layout=L, state=state, meshes=tuple(meshes), crop=crop, water_z=L.water_z)


__all__ = [
    "CLUTTER_CATEGORIES",
    "Crop",
    "Scene",
    "SceneMesh",
    "build_scene",
    "built_solid",
    "built_volume_fraction",
    "default_crop",
    "terrain_heights",
    "vehicle_spot",
]


def ground_meshes(xy: np.ndarray, h: np.ndarray, h_nat: np.ndarray, ni: int, nj: int) -> list[SceneMesh]:
    """An ni x nj height grid as two meshes: "terrain" where the ground is natural, "fill" where earthwork
    moved it (a triangle is natural only when all three corners are)."""
    vertices = np.column_stack([xy, h])
    i = (np.arange(ni - 1)[:, None] * nj + np.arange(nj - 1)[None, :]).ravel()
    faces = np.concatenate([np.column_stack([i, i + nj, i + nj + 1]), np.column_stack([i, i + nj + 1, i + 1])])
    natural = np.abs(h - h_nat) < 1e-6
    tri_natural = natural[faces].all(axis=1)
    out = []
    for category, mask in (("terrain", tri_natural), ("fill", ~tri_natural)):
        f = faces[mask]
        used = np.unique(f)
        remap = np.full(len(vertices), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        out.append(SceneMesh(category, vertices[used], remap[f]))
    return out
