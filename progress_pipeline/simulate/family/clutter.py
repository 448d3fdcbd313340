"""What stands on a family site besides the bridge and the ground, placed from the seed: spoil piles (some
heaped against finished walls and piers, screening them), parked vehicles and equipment near the day's
work, and vegetation (shrubs and trees) off the works. Only positions and sizes here; site.py makes meshes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..scene import _polygon_distance
from .design import Design, wingwall_quad
from .ground import channel_centre
from .params import P_CLUTTER, P_VEGETATION, stream
from .sequence import STAGE_ONE, Sequence
from .terrain import HAUL_HALF_WIDTH, side_road_y, site_crop


@dataclass(frozen=True)
class Spoil:
    centre: tuple[float, float]  # plan
    radii: tuple[float, float]  # base half-axes
    angle: float  # rad, of the first half-axis
    height: float
    start: float  # days on site
    end: float
    target: str | None  # the element it was heaped against, if any


@dataclass(frozen=True)
class Vehicle:
    kind: str  # pickup | truck | excavator | loader | crane
    centre: tuple[float, float]
    heading: float  # rad
    on_deck: bool


@dataclass(frozen=True)
class Plant:
    kind: str  # shrub | tree
    centre: tuple[float, float]
    radius: float
    height: float


VEHICLE_SIZE = {"pickup": (5.6, 2.0), "truck": (8.0, 2.5), "excavator": (5.0, 3.2), "loader": (6.5, 2.6)}
VEHICLE_SIZE["crane"] = (11.0, 2.8)


def _footprints(design: Design) -> list[np.ndarray]:
    return [e.plan_footprint for e in design.elements.values()]


def is_free(design: Design, xy: np.ndarray, margin: float, footprints: list[np.ndarray] | None = None) -> np.ndarray:
    """Plan points (N, 2) at least ``margin`` off every element, off the haul roads and the deck's plan, in the
    crop."""
    p = design.params
    footprints = footprints if footprints is not None else _footprints(design)
    ok = np.ones(len(xy), dtype=bool)
    for poly in footprints:
        ok &= _polygon_distance(xy, poly) > margin
    xi = design.xi(xy[:, 0], xy[:, 1])
    y = xy[:, 1]
    for side in p.side_roads:
        ok &= np.abs(y - side_road_y(design, side)) > HAUL_HALF_WIDTH + margin
    road = (y > -margin) & (y < p.width + margin)  # the approach roads and the deck
    ok &= ~road
    crop = site_crop(design)
    ok &= (xi > crop.xi[0] + 3) & (xi < crop.xi[1] - 3) & (y > crop.y[0] + 3) & (y < crop.y[1] - 3)
    return ok


def _near_works(design: Design, r: np.random.Generator, target: np.ndarray, lo: float, hi: float, tries: int = 40):
    """A free plan point lo..hi metres from a plan polygon, or None."""
    c = target.mean(axis=0)
    fps = _footprints(design)
    for _ in range(tries):
        a = r.uniform(0, 2 * math.pi)
        d = r.uniform(lo, hi)
        q = c + (d + 0.5 * np.ptp(target, axis=0).max()) * np.array([math.cos(a), math.sin(a)])
        if is_free(design, q[None, :], 0.8, fps)[0]:
            return q
    return None


def draw_spoil(design: Design, sequence: Sequence) -> tuple[Spoil, ...]:
    """1-4 piles; most heaped against a finished wingwall or pier (screening it), some in the open."""
    p = design.params
    r = stream(p.seed, P_CLUTTER, 0)
    first, last = sequence.days[0], sequence.days[-1]
    out = []
    walls = [e for e in design.elements.values() if e.kind == "wingwall"]
    piers = [e for e in design.elements.values() if e.kind == "pier"]
    for k in range(int(r.integers(1, 5))):
        height = float(r.uniform(1.2, 3.0))
        radii = (float(r.uniform(2.0, 4.5)), float(r.uniform(1.5, 3.0)))
        span = float(r.uniform(10, 60))
        start = float(r.uniform(first - 40, last - 5))
        target = None
        u = r.random()
        if walls and u < 0.55:  # against a wingwall's outer face, once the wall is up
            el = walls[int(r.integers(len(walls)))]
            q = wingwall_quad(p, el.end, el.side)
            along = float(r.uniform(0.3, 0.8))
            base = q[0] + along * (q[1] - q[0])
            out_dir = (q[2] - q[1]) / np.linalg.norm(q[2] - q[1])
            centre = base + out_dir * (0.4 * radii[1] + 0.3)
            axis = (q[1] - q[0]) / np.linalg.norm(q[1] - q[0])
            angle = math.atan2(axis[1], axis[0])
            done = sequence.plans[el.name].complete
            start = max(start, done + 2.0) if done > STAGE_ONE else start
            if p.staged and el.side == p.stage_side and k == 0:  # the demo's spoil over the first stage's walls
                start, span = first - 30.0, float(r.uniform(5, 40))
            target = el.name
        elif piers and u < 0.75:  # beside a pier, below the soffit
            el = piers[int(r.integers(len(piers)))]
            poly = el.plan_footprint
            c = poly.mean(axis=0)
            side = 1.0 if r.random() < 0.5 else -1.0
            centre = c + np.array([0.0, side * (0.5 * np.ptp(poly[:, 1]) * r.uniform(0.2, 0.6))])
            centre = centre + np.array([side * (0.8 + 0.3 * radii[0]), 0.0])
            height = min(height, 1.5)
            angle = 0.0
            done = sequence.plans[el.name].complete
            start = max(start, done + 2.0) if done > STAGE_ONE else start
            target = el.name
        else:
            q = _near_works(design, r, np.array([design.center[:2]]), 8.0, 25.0)
            if q is None:
                continue
            centre, angle = q, float(r.uniform(0, math.pi))
        out.append(Spoil(tuple(float(v) for v in centre), radii, float(angle), height, start, start + span, target))
    return tuple(out)


def active_elements(design: Design, sequence: Sequence, day: float) -> list[str]:
    """Elements worked on around ``day``: forms standing, a pit open or a pour within a week."""
    out = []
    for name, plan in sequence.plans.items():
        busy = plan.forms_on(day) is not None or any(abs(pp.day - day) < 7 for pp in plan.pours)
        pit = sequence.pits.get(name)
        if busy or (pit and pit[0] <= day < pit[1]):
            out.append(name)
    return out


def draw_vehicles(design: Design, sequence: Sequence, k: int) -> tuple[Vehicle, ...]:
    """Scan date k's vehicles: pickups and trucks by the work, an excavator by an open pit, a crane while
    girders go up, a truck on a finished deck when the parapets or sidewalks are being built."""
    p = design.params
    day = sequence.days[k]
    r = stream(p.seed, P_CLUTTER, 100 + k)
    busy = active_elements(design, sequence, day)
    kinds = ["pickup"] * int(r.integers(0, 3))
    pit_open = any(n in sequence.pits and sequence.pits[n][0] <= day < sequence.pits[n][1] for n in busy)
    if pit_open and r.random() < 0.7:
        kinds.append("excavator" if r.random() < 0.6 else "loader")
    if any(design.elements[n].kind == "girders" for n in busy) and r.random() < 0.6:
        kinds.append("crane")
    if r.random() < 0.4:
        kinds.append("truck")
    out = []
    fps = _footprints(design)
    deck_done = all(sequence.plans[n].built(day) >= 1 for n in sequence.plans if n.startswith("Deck_Span_"))
    for kind in kinds:
        on_deck = (
            deck_done
            and kind in ("pickup", "truck")
            and any(design.elements[n].kind in ("parapet", "sidewalk") for n in busy)
            and r.random() < 0.6
        )
        heading = float(r.choice([0.0, math.pi]) + r.uniform(-0.2, 0.2))
        if on_deck:
            xi = r.uniform(2.0, design.length - 2.0)
            y = r.uniform(3.0, p.width - 3.0)
            out.append(Vehicle(kind, tuple(float(v) for v in design.xy(xi, y)), heading, True))
            continue
        names = busy or list(design.elements)
        target = design.elements[names[int(r.integers(len(names)))]]
        q = _near_works(design, r, target.plan_footprint, 2.0, 9.0)
        if q is None:
            continue
        # nothing of the vehicle may stand on an element: its corners must be free too
        L, W = VEHICLE_SIZE[kind]
        c, s = math.cos(heading), math.sin(heading)
        corners = q + np.array(
            [[a * L / 2 * c - b * W / 2 * s, a * L / 2 * s + b * W / 2 * c] for a in (-1, 1) for b in (-1, 1)]
        )
        if not is_free(design, corners, 0.3, fps).all():
            continue
        out.append(Vehicle(kind, (float(q[0]), float(q[1])), heading, False))
    return tuple(out)


def draw_vegetation(design: Design) -> tuple[Plant, ...]:
    """5-40 shrubs and trees off the works, half of them along the channel's banks."""
    p = design.params
    r = stream(p.seed, P_VEGETATION)
    crop = site_crop(design)
    n = int(r.integers(5, 41))
    fps = _footprints(design)
    c = channel_centre(p)
    out = []
    for _ in range(4 * n):
        if len(out) >= n:
            break
        if r.random() < 0.5:
            xi = c + r.choice([-1.0, 1.0]) * (p.channel_half_width + r.uniform(0.5, 6.0))
        else:
            xi = r.uniform(crop.xi[0] + 3, crop.xi[1] - 3)
        y = r.uniform(crop.y[0] + 3, crop.y[1] - 3)
        xy = design.xy(xi, y)
        tree = r.random() < 0.3
        radius = float(r.uniform(1.5, 3.0) if tree else r.uniform(0.5, 1.5))
        if not is_free(design, xy[None, :], radius + 1.5, fps)[0]:
            continue
        height = float(r.uniform(4.0, 8.0) if tree else r.uniform(0.6, 2.0))
        out.append(Plant("tree" if tree else "shrub", (float(xy[0]), float(xy[1])), radius, height))
    return tuple(out)
