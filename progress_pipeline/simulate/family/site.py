"""The as-built scene of a family site on one scan date, as triangle meshes with a category each.

Categories: an element name (its built part: its convex pieces clipped at the built fraction along its
build direction), "formwork" (panels 3-5 cm proud of the faces a pour fills), "falsework" (shoring posts
and the soffit platform under a slab span), "terrain" and "fill" (the ground), "road" (approach pavement
and the wearing surface), "spoil", "vehicle" (pickups), "equipment" (trucks, excavators, loaders, cranes),
"railing" (on parapets and deck edges; not in the design), "barrier" (temporary, along a staged joint) and
"vegetation" (shrubs and trees: clouds of small facets that return scattered points).
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass

import numpy as np

from ..geometry import Mesh, box, formwork_skins, hull_mesh, merge_meshes
from ..lidar import CATEGORY_CODES
from ..scene import SceneMesh
from .clutter import Plant, Spoil, Vehicle, draw_spoil, draw_vegetation, draw_vehicles
from .design import Design, clipped_parts, extent, parapet_height, sidewalk_y, skew_box
from .ground import water_level
from .params import P_VEGETATION, stream
from .sequence import PassPlan, Sequence
from .terrain import GroundOn, SiteCrop, site_crop, terrain_meshes

CLUTTER = ("formwork", "falsework", "terrain", "fill", "road", "spoil", "vehicle", "equipment", "railing")
CLUTTER += ("barrier", "vegetation")
FORM_GAP, FORM_THICKNESS = 0.03, 0.02  # form panel faces 3 and 5 cm outside the concrete face
ACWS_THICKNESS = 0.05
FALSEWORK_SPACING = 2.0  # m between shoring posts
BARRIER_HEIGHT, BARRIER_BASE, BARRIER_TOP = 0.81, 0.60, 0.15


def category_codes(design: Design) -> dict[str, int]:
    """Hit codes: clutter 20-31 (ground and outliers as the lidar's CATEGORY_CODES, whose water and outlier
    tests use them), elements 40 + their index in name order."""
    codes = {"formwork": 20, "road": 23, "vehicle": 24, "railing": 25, "falsework": 26, "spoil": 27}
    codes.update({"vegetation": 28, "equipment": 29, "barrier": 31})
    codes.update({k: CATEGORY_CODES[k] for k in ("terrain", "fill", "outlier")})
    codes.update({name: 40 + i for i, name in enumerate(design.elements)})
    assert len(set(codes.values())) == len(codes), "hit codes must be distinct"
    return codes


@dataclass(frozen=True)
class SiteDate:
    """What stands on site on one scan date."""

    index: int
    day: int
    date: dt.date
    built: dict[str, float]  # element -> fraction along its direction
    forms: dict[str, tuple[float, float]]  # element -> fraction range with forms standing
    falsework: tuple[str, ...]
    spoil: tuple[Spoil, ...]
    vehicles: tuple[Vehicle, ...]
    railings: tuple[str, ...]  # parapets and deck edges ("Edge_L") carrying a railing
    barrier: bool
    acws: bool
    passes: tuple[PassPlan, ...]

    @property
    def key(self) -> str:
        return self.date.isoformat()


@dataclass(frozen=True)
class SiteScene:
    layout: Design  # what the lidar's crop test asks for
    meshes: tuple[SceneMesh, ...]
    crop: SiteCrop
    water_z: float


def site_dates(design: Design, sequence: Sequence) -> list[SiteDate]:
    spoil = draw_spoil(design, sequence)
    out = []
    for k, (day, date) in enumerate(zip(sequence.days, sequence.dates)):
        forms = {}
        for name, plan in sequence.plans.items():
            on = plan.forms_on(day)
            if on is not None:
                forms[name] = on
        out.append(
            SiteDate(
                index=k,
                day=int(day),
                date=date,
                built={name: plan.built(day) for name, plan in sequence.plans.items()},
                forms=forms,
                falsework=tuple(n for n, (a, b) in sorted(sequence.falsework.items()) if a <= day < b),
                spoil=tuple(s for s in spoil if s.start <= day < s.end),
                vehicles=draw_vehicles(design, sequence, k),
                railings=tuple(n for n, d in sorted(sequence.railings.items()) if d <= day),
                barrier=sequence.barrier is not None and sequence.barrier[0] <= day < sequence.barrier[1],
                acws=day >= sequence.acws,
                passes=sequence.passes[k],
            )
        )
    return out


# ------------------------------------------------------------------------------------------ pieces


def built_meshes(design: Design, sequence: Sequence, state: SiteDate) -> list[SceneMesh]:
    out = []
    for name, el in design.elements.items():
        f = state.built[name]
        if f <= 0:
            continue
        parts = clipped_parts(el, np.asarray(sequence.plans[name].vector), 0.0, f)
        if parts:
            v, faces = merge_meshes([part.mesh() for part in parts])
            out.append(SceneMesh(name, v, faces))
    return out


def formwork_meshes(design: Design, sequence: Sequence, state: SiteDate) -> list[Mesh]:
    panels = []
    for name, (lo, hi) in sorted(state.forms.items()):
        el = design.elements[name]
        d = np.asarray(sequence.plans[name].vector)
        tmin, tmax = extent(el, d)
        t_lo = tmin + lo * (tmax - tmin)
        for part in clipped_parts(el, d, lo, hi):
            v, f = part.mesh()
            if lo > 0 and abs(d[2]) < 0.5:  # no panel on the joint against concrete already cast
                panels += formwork_skins(
                    v, f, gap=FORM_GAP, thickness=FORM_THICKNESS, exclude_normal=-d, exclude_offset=-t_lo
                )
            else:
                panels += formwork_skins(v, f, gap=FORM_GAP, thickness=FORM_THICKNESS)
    return panels


def falsework_meshes(design: Design, sequence: Sequence, ground: GroundOn, state: SiteDate) -> list[Mesh]:
    """Shoring posts on a grid under the part of a slab span cast on it (what was not built when the
    falsework went up), up to a soffit platform just under the slab."""
    p = design.params
    out = []
    b = design.bearings
    for name in state.falsework:
        k = design.elements[name].index
        plan = sequence.plans[name]
        f = plan.built(sequence.falsework[name][0])
        xi_rng, y_rng = (b[k - 1], b[k]), (0.0, p.width)
        d = plan.vector
        if abs(d[1]) > 0.5:  # across: the part not yet cast is a band of the width
            y_rng = (f * p.width, p.width) if d[1] > 0 else (0.0, (1 - f) * p.width)
        elif f > 0:  # along
            cut = b[k - 1] + f * (b[k] - b[k - 1]) if d[0] > 0 else b[k] - f * (b[k] - b[k - 1])
            xi_rng = (cut, b[k]) if d[0] > 0 else (b[k - 1], cut)
        xi = np.arange(xi_rng[0] + 0.6, xi_rng[1] - 0.6 + 1e-6, FALSEWORK_SPACING)
        y = np.arange(y_rng[0] + 0.6, y_rng[1] - 0.6 + 1e-6, FALSEWORK_SPACING)
        XI, Y = np.meshgrid(xi, y, indexing="ij")
        xy = design.xy(XI.ravel(), Y.ravel())
        heights = ground(xy)[0] if len(xy) else np.zeros(0)
        top = -p.depth - 0.12
        for (x, yy), g in zip(xy, heights):
            if g < top - 0.3:
                out.append(box([x - 0.075, yy - 0.075, g - 0.2], [x + 0.075, yy + 0.075, top]).mesh())
        out.append(skew_box(p.tan_skew, xi_rng, y_rng, (top, -p.depth)).mesh())
    return out


def road_meshes(design: Design, state: SiteDate, crop: SiteCrop) -> list[Mesh]:
    p = design.params
    T, W, lp, tp = design.length, design.width, p.approach_length, p.approach_thickness
    top = ACWS_THICKNESS if state.acws else 0.0
    parts = [
        skew_box(p.tan_skew, (crop.xi[0] - 2, -lp), (0.0, W), (-tp, top)),
        skew_box(p.tan_skew, (T + lp, crop.xi[1] + 2), (0.0, W), (-tp, top)),
    ]
    if state.acws:
        y0 = sidewalk_y(p, "R")[1] if "R" in p.sidewalks else (p.parapet_base if "R" in p.parapets else 0.0)
        y1 = sidewalk_y(p, "L")[0] if "L" in p.sidewalks else (W - p.parapet_base if "L" in p.parapets else W)
        parts += [
            skew_box(p.tan_skew, (-lp, 0.0), (0.0, W), (0.0, top)),
            skew_box(p.tan_skew, (T, T + lp), (0.0, W), (0.0, top)),
            skew_box(p.tan_skew, (0.0, T), (y0, y1), (0.0, top)),
        ]
    return [part.mesh() for part in parts]


def railing_meshes(design: Design, state: SiteDate) -> list[Mesh]:
    """Posts every 2.4 m and a top rail on a parapet's top (or two rails on a bare deck edge)."""
    p = design.params
    out = []
    for name in state.railings:
        side = name[-1]
        if name.startswith("Parapet_"):
            z0 = parapet_height(p, side)
            yc = p.parapet_top / 2 if side == "R" else p.width - p.parapet_top / 2
            rails = [(z0 + 0.35, z0 + 0.45)]
            post = 0.45
        else:
            z0 = 0.0
            yc = 0.15 if side == "R" else p.width - 0.15
            rails = [(0.5, 0.58), (0.98, 1.06)]
            post = 1.06
        for xi in np.arange(0.6, design.length - 0.5, 2.4):
            x, y = design.xy(xi, yc)
            out.append(box([x - 0.075, y - 0.05, z0], [x + 0.075, y + 0.05, z0 + post]).mesh())
        for a, b in rails:
            out.append(
                skew_box(p.tan_skew, (0.3, design.length - 0.3), (yc - 0.05, yc + 0.05), (z0 + a, z0 + b)).mesh()
            )
    return out


def barrier_meshes(design: Design, sequence: Sequence, state: SiteDate) -> list[Mesh]:
    """Jersey barrier segments along the staged joint, on the open half."""
    if not state.barrier or sequence.stage_joint is None:
        return []
    p = design.params
    inward = -1.0 if p.stage_side == "R" else 1.0  # from the joint towards the open half
    yc = sequence.stage_joint + inward * (BARRIER_BASE / 2 + 0.3)
    out = []
    for xi0 in np.arange(-p.approach_length, design.length + p.approach_length - 3.8, 3.9):
        pts = []
        for xi in (xi0, xi0 + 3.8):
            for dy, z in ((BARRIER_BASE / 2, 0.0), (BARRIER_TOP / 2, BARRIER_HEIGHT)):
                for s in (-1.0, 1.0):
                    x, y = design.xy(xi, yc + s * dy)
                    pts.append([x, y, z])
        out.append(hull_mesh(np.array(pts)))
    return out


def spoil_meshes(design: Design, ground: GroundOn, state: SiteDate) -> list[Mesh]:
    """A mound per pile: the hull of its base ellipse (set into the ground) and a smaller top; under the
    spans kept 0.4 m below the soffit."""
    p = design.params
    out = []
    ring = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    for s in state.spoil:
        c = np.asarray(s.centre)
        ca, sa = math.cos(s.angle), math.sin(s.angle)
        local = np.column_stack([s.radii[0] * np.cos(ring), s.radii[1] * np.sin(ring)])
        base_xy = c + local @ np.array([[ca, sa], [-sa, ca]])
        g = ground(np.vstack([base_xy, c]))[0]
        z0 = float(g.min()) - 0.3
        top = float(g[-1]) + s.height
        xi = design.xi(c[0], c[1])
        if -2.0 <= xi <= design.length + 2.0 and -3.0 <= c[1] <= p.width + 3.0:
            top = min(top, -p.depth - 0.4)
        if top <= z0 + 0.3:
            continue
        top_xy = c + 0.3 * (base_xy - c)
        pts = np.vstack([np.column_stack([base_xy, np.full(16, z0)]), np.column_stack([top_xy, np.full(16, top)])])
        out.append(hull_mesh(pts))
    return out


def _oriented_box(centre: np.ndarray, heading: float, lo, hi) -> Mesh:
    """A box given in a vehicle's frame (x forward), turned by ``heading`` about z and moved to ``centre``."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    c, s = math.cos(heading), math.sin(heading)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return hull_mesh(corners @ R.T + centre)


_SHAPES = {  # boxes (lo, hi) in the vehicle frame, x forward, centred in plan
    "pickup": [((-2.8, -1.0, 0.5), (2.8, 1.0, 1.2)), ((0.2, -0.95, 1.2), (2.4, 0.95, 1.9))]
    + [((x, y, 0.0), (x + 0.75, y + 0.3, 0.75)) for x in (-2.2, 1.5) for y in (-1.0, 0.7)],
    "truck": [
        ((-4.0, -1.25, 0.6), (4.0, 1.25, 1.4)),
        ((2.2, -1.2, 1.4), (4.0, 1.2, 3.2)),
        ((-4.0, -1.25, 1.4), (2.0, 1.25, 2.8)),
    ]
    + [((x, y, 0.0), (x + 1.0, y + 0.4, 1.0)) for x in (-3.2, -1.8, 2.6) for y in (-1.25, 0.85)],
    "excavator": [
        ((-2.5, -1.6, 0.0), (2.5, -0.9, 0.9)),
        ((-2.5, 0.9, 0.0), (2.5, 1.6, 0.9)),
        ((-1.8, -1.4, 0.9), (1.6, 1.4, 2.1)),
    ]
    + [((0.4, -1.3, 2.1), (1.4, -0.3, 3.1)), ((1.6, -0.3, 1.6), (4.5, 0.3, 3.8))],
    "loader": [
        ((-3.2, -1.3, 0.4), (2.0, 1.3, 1.9)),
        ((-1.0, -0.8, 1.9), (0.6, 0.8, 3.1)),
        ((2.0, -1.3, 0.0), (3.3, 1.3, 1.0)),
    ]
    + [((x, y, 0.0), (x + 1.3, y + 0.5, 1.3)) for x in (-2.6, 0.6) for y in (-1.3, 0.8)],
    "crane": [
        ((-5.5, -1.4, 0.5), (5.5, 1.4, 2.2)),
        ((-1.5, -1.2, 2.2), (1.5, 1.2, 3.5)),
        ((0.0, -0.4, 3.0), (9.0, 0.4, 3.8)),
    ]
    + [((x, y, 0.0), (x + 1.1, y + 0.4, 1.1)) for x in (-4.5, -3.0, 2.5, 4.0) for y in (-1.4, 1.0)],
}


def vehicle_meshes(design: Design, ground: GroundOn, state: SiteDate) -> dict[str, list[Mesh]]:
    out: dict[str, list[Mesh]] = {"vehicle": [], "equipment": []}
    for v in state.vehicles:
        c = np.asarray(v.centre)
        if v.on_deck:
            z = ACWS_THICKNESS if state.acws else 0.0
        else:
            L = 3.0
            probe = c + np.array([[a, b] for a in (-L, 0, L) for b in (-1.2, 0, 1.2)])
            z = float(ground(probe)[0].max())
        category = "vehicle" if v.kind == "pickup" else "equipment"
        for lo, hi in _SHAPES[v.kind]:
            out[category].append(_oriented_box(np.array([c[0], c[1], z]), v.heading, lo, hi))
    return out


def plant_meshes(design: Design, ground: GroundOn, plants: tuple[Plant, ...]) -> list[Mesh]:
    """Each plant a cloud of small random facets in an ellipsoid (and a trunk for a tree): the scattered,
    noisy returns of leaves. The facets are drawn once per plant (the same on every date)."""
    out = []
    if not plants:
        return out
    heights = ground(np.array([pl.centre for pl in plants]))[0]
    for i, (pl, g) in enumerate(zip(plants, heights)):
        r = stream(design.params.seed, P_VEGETATION, 1000 + i)
        c = np.asarray(pl.centre)
        g = float(g)
        if pl.kind == "tree":
            trunk = pl.height - 2 * pl.radius
            out.append(box([c[0] - 0.15, c[1] - 0.15, g - 0.3], [c[0] + 0.15, c[1] + 0.15, g + trunk + 0.3]).mesh())
            centre = np.array([c[0], c[1], g + trunk + pl.radius])
            radii = np.array([pl.radius, pl.radius, pl.radius])
            n = 500
        else:
            centre = np.array([c[0], c[1], g + pl.height / 2])
            radii = np.array([pl.radius, pl.radius, pl.height / 2])
            n = 200
        u = r.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        at = centre + u * radii * r.random((n, 1)) ** (1 / 3)
        size = r.uniform(0.08, 0.2, (n, 1, 1))
        tri = at[:, None, :] + size * r.normal(size=(n, 3, 3))
        v = tri.reshape(-1, 3)
        f = np.arange(3 * n, dtype=np.int64).reshape(-1, 3)
        out.append((v, f))
    return out


# ------------------------------------------------------------------------------------------ the scene


def build_site_scene(
    design: Design, sequence: Sequence, state: SiteDate, plants: tuple[Plant, ...] | None = None
) -> SiteScene:
    """Everything on site on ``state``'s date, in the design frame."""
    crop = site_crop(design)
    plants = draw_vegetation(design) if plants is None else plants
    ground = GroundOn(design, sequence, state.day)
    meshes = built_meshes(design, sequence, state)
    groups: dict[str, list[Mesh]] = {
        "formwork": formwork_meshes(design, sequence, state),
        "falsework": falsework_meshes(design, sequence, ground, state),
        "road": road_meshes(design, state, crop),
        "spoil": spoil_meshes(design, ground, state),
        "railing": railing_meshes(design, state),
        "barrier": barrier_meshes(design, sequence, state),
        "vegetation": plant_meshes(design, ground, plants),
        **vehicle_meshes(design, ground, state),
    }
    for category, parts in groups.items():
        if parts:
            v, f = merge_meshes(parts)
            meshes.append(SceneMesh(category, v, f))
    meshes += terrain_meshes(design, ground, crop)
    return SiteScene(layout=design, meshes=tuple(meshes), crop=crop, water_z=water_level(design.params))
