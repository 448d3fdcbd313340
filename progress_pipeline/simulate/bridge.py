"""The demo bridge's design model: a Truax-Creek-like single-span bridge with the 12 elements of SPR 811.

Design frame (local, metres, right-handed): x along the bridge axis from south to north, y across it
from east to west, z up. The origin is the south-east top corner of the deck: the deck spans
0 <= x - y*tan(skew) <= length, 0 <= y <= width, -deck_thickness <= z <= 0 (z = 0 is the road grade).

Staged construction (report section 3.1): the east half carries the northbound lane and was built first;
"right" elements (Wingwall_NR/SR) are on the east side, "left" ones (NL/SL) on the west, as seen driving
north (Table 5.4: NR/SR complete from the first date, NL/SL built with the southbound half). Every element is
one closed, coarse triangle mesh, as a Revit/STL export would give.

The abutments' backwalls rise to the road grade between the deck ends and the end panels, which start
behind them: the report's method, which measures only an element's top face (section 5.1.3), read the
abutments 31-35 % on the first three dates (Table 5.5) with the end panels' east halves already in place
(36 / 35 %), so the abutments' top face was in the open beside the end panels, not under them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geometry import ConvexSolid, Mesh, PrismSolid, Solid

# Table 5.4 order.
ELEMENT_NAMES = (
    "Abutment_N",
    "Abutment_S",
    "BridgeEndPanel_N",
    "BridgeEndPanel_S",
    "Deck",
    "Parapet_E",
    "Parapet_W",
    "Sidewalk",
    "Wingwall_NL",
    "Wingwall_NR",
    "Wingwall_SL",
    "Wingwall_SR",
)


@dataclass(frozen=True)
class BridgeLayout:
    """Dimensions in metres, angles in degrees. Defaults: the Truax Creek bridge (108 ft x 42 ft)."""

    name: str = "truax"
    length_m: float = 32.92  # deck length along the axis (108 ft)
    width_m: float = 12.80  # out-to-out deck width (42 ft)
    skew_deg: float = 0.0  # angle of the abutment lines from the perpendicular to the axis
    deck_thickness: float = 0.90  # precast box beams plus topping
    abutment_seat: float = 1.00  # abutment length under the deck end (bearing seat)
    abutment_back: float = 0.60  # backwall thickness behind the deck end; its top is at the road grade
    abutment_base_z: float = -3.40  # bottom of the abutment (top of footing)
    abutment_overhang: float = 0.30  # abutment extends this far beyond each deck edge
    end_panel_length: float = 6.10  # approach slab (20 ft)
    end_panel_thickness: float = 0.30
    parapet_base: float = 0.45  # parapet width at the base
    parapet_top: float = 0.25  # parapet width at the top
    parapet_height: float = 0.81  # above the surface beside it (32 in)
    curb_height: float = 0.20  # vertical lower part of the traffic face
    sidewalk_width: float = 1.80
    sidewalk_height: float = 0.20
    wingwall_length: float = 5.50
    wingwall_thickness: float = 0.35
    wingwall_flare_deg: float = 30.0  # angle from the bridge axis, outward
    wingwall_top_z: float = -0.10  # top at the abutment end
    wingwall_top_drop: float = 0.0  # the top falls by this much towards the far end
    # terrain
    creek_bed_z: float = -4.00
    creek_toe_z: float = -2.60  # ground at the abutment fronts
    creek_bed_half_width: float = 4.0
    ground_z: float = -2.00  # natural ground away from the creek
    water_z: float = -3.70  # no lidar return from the water surface below this
    shoulder_z: float = -0.15  # embankment shoulder beside the end panels and road
    acws_thickness: float = 0.05  # asphalt wearing surface paved over deck and end panels at the end (10/22)

    @property
    def tan_skew(self) -> float:
        return math.tan(math.radians(self.skew_deg))

    def xy(self, xi, y) -> np.ndarray:
        """Design x, y from the skew coordinate xi (= x - y tan(skew)) and y."""
        xi = np.asarray(xi, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        return np.stack([xi + y * self.tan_skew, y], axis=-1)

    def xi(self, x, y) -> np.ndarray:
        return np.asarray(x, dtype=np.float64) - np.asarray(y, dtype=np.float64) * self.tan_skew

    def end_panel_xi(self, north: bool) -> tuple[float, float]:
        """An end panel's extent along the axis (skew coordinate): from the backwall's back face outward."""
        if north:
            near = self.length_m + self.abutment_back
            return near, near + self.end_panel_length
        near = -self.abutment_back
        return near - self.end_panel_length, near

    @property
    def approach_xi(self) -> tuple[float, float]:
        """Where the approach roadway meets the far ends of the two end panels."""
        return self.end_panel_xi(north=False)[0], self.end_panel_xi(north=True)[1]

    @property
    def center(self) -> np.ndarray:
        """Middle of the deck top (the drift pivot)."""
        return np.array([self.length_m / 2 + self.width_m / 2 * self.tan_skew, self.width_m / 2, 0.0])

    @property
    def sidewalk_y(self) -> tuple[float, float]:
        y1 = self.width_m - self.parapet_base
        return y1 - self.sidewalk_width, y1


LAYOUTS: dict[str, BridgeLayout] = {
    "truax": BridgeLayout(),
    # A longer, wider, skewed bridge with other proportions (sloped wingwall tops, taller parapets):
    # for checking a method on a layout it was not tuned on.
    "long-skewed": BridgeLayout(
        name="long-skewed",
        length_m=48.80,
        width_m=15.20,
        skew_deg=20.0,
        deck_thickness=1.15,
        abutment_seat=1.20,
        abutment_back=0.75,
        abutment_base_z=-4.20,
        abutment_overhang=0.40,
        end_panel_length=7.60,
        end_panel_thickness=0.35,
        parapet_base=0.50,
        parapet_top=0.30,
        parapet_height=1.07,
        curb_height=0.25,
        sidewalk_width=1.50,
        sidewalk_height=0.25,
        wingwall_length=7.50,
        wingwall_thickness=0.40,
        wingwall_flare_deg=40.0,
        wingwall_top_z=-0.10,
        wingwall_top_drop=1.60,
        creek_bed_z=-5.00,
        creek_toe_z=-3.40,
        creek_bed_half_width=6.0,
        ground_z=-2.60,
        water_z=-4.60,
        shoulder_z=-0.15,
    ),
}


def get_layout(layout: str | BridgeLayout) -> BridgeLayout:
    if isinstance(layout, BridgeLayout):
        return layout
    try:
        return LAYOUTS[layout]
    except KeyError:
        raise ValueError(f"unknown layout {layout!r}; expected one of {', '.join(LAYOUTS)}") from None


# ------------------------------------------------------------------------------------------ half-spaces


def _xi_range(L: BridgeLayout, lo: float, hi: float) -> tuple[list, list]:
    """Half-spaces lo <= x - y tan(skew) <= hi."""
    t = L.tan_skew
    return [[-1.0, t, 0.0], [1.0, -t, 0.0]], [-lo, hi]


def _range(axis: int, lo: float, hi: float) -> tuple[list, list]:
    e = [0.0, 0.0, 0.0]
    e[axis] = 1.0
    return [[-v for v in e], e], [-lo, hi]


def _convex(*parts: tuple[list, list]) -> ConvexSolid:
    A, b = [], []
    for a, o in parts:
        A += a
        b += o
    return ConvexSolid(np.array(A), np.array(b))


def slab(L: BridgeLayout, xi: tuple[float, float], y: tuple[float, float], z: tuple[float, float]) -> ConvexSolid:
    """A box whose ends follow the skew: xi (along the axis), y and z ranges."""
    return _convex(_xi_range(L, *xi), _range(1, *y), _range(2, *z))


def _parapet(L: BridgeLayout, east: bool) -> ConvexSolid:
    """Parapet with a vertical curb face and a sloped traffic face above it; ends follow the skew."""
    W = L.width_m
    base = 0.0
    height = L.parapet_height + (0.0 if east else L.sidewalk_height)
    curb = L.curb_height if east else L.sidewalk_height
    k = (L.parapet_base - L.parapet_top) / (height - curb)
    # inner (traffic-side) distance from the outer edge: s <= base width (curb), s + k (z - curb) <= base width
    if east:  # s = y
        inner = ([[0.0, 1.0, 0.0], [0.0, 1.0, k]], [L.parapet_base, L.parapet_base + k * curb])
        outer = ([[0.0, -1.0, 0.0]], [0.0])
    else:  # s = W - y
        inner = ([[0.0, -1.0, 0.0], [0.0, -1.0, k]], [L.parapet_base - W, L.parapet_base - W + k * curb])
        outer = ([[0.0, 1.0, 0.0]], [W])
    return _convex(_xi_range(L, 0.0, L.length_m), _range(2, base, base + height), inner, outer)


def parapet_height(L: BridgeLayout, name: str) -> float:
    return L.parapet_height + (0.0 if name == "Parapet_E" else L.sidewalk_height)


def _abutment_prism(L: BridgeLayout, north: bool, prof_xi_z: list[tuple[float, float]]) -> PrismSolid:
    """A profile in (xi, z) extruded across the full width plus the overhangs."""
    y0 = -L.abutment_overhang
    profile = np.array([[xi + y0 * L.tan_skew, y0, z] for xi, z in prof_xi_z])
    span = L.width_m + 2 * L.abutment_overhang
    return PrismSolid(profile, np.array([span * L.tan_skew, span, 0.0]))


def _abutment(L: BridgeLayout, north: bool) -> PrismSolid:
    """L-shaped profile (seat under the deck end, backwall behind it up to the road grade, its top between
    the deck end and the end panel) extruded across the full width."""
    s = -1.0 if north else 1.0  # towards the span
    x0 = L.length_m if north else 0.0
    td = L.deck_thickness
    prof_xi_z = [
        (x0 - s * L.abutment_back, L.abutment_base_z),
        (x0 + s * L.abutment_seat, L.abutment_base_z),
        (x0 + s * L.abutment_seat, -td),
        (x0, -td),
        (x0, 0.0),
        (x0 - s * L.abutment_back, 0.0),
    ]
    return _abutment_prism(L, north, prof_xi_z)


def abutment_stem(layout: str | BridgeLayout, name: str) -> PrismSolid:
    """The abutment below its bearing seat (the backwall above it left off): the lift formed and cast first."""
    L = get_layout(layout)
    north = name == "Abutment_N"
    s = -1.0 if north else 1.0
    x0 = L.length_m if north else 0.0
    td = L.deck_thickness
    prof_xi_z = [
        (x0 - s * L.abutment_back, L.abutment_base_z),
        (x0 + s * L.abutment_seat, L.abutment_base_z),
        (x0 + s * L.abutment_seat, -td),
        (x0 - s * L.abutment_back, -td),
    ]
    return _abutment_prism(L, north, prof_xi_z)


def wingwall_footprint(L: BridgeLayout, name: str) -> np.ndarray:
    """Plan quad (4, 2) of a wingwall: Q0 abutment back corner, Q1 far inner end, Q2 far outer end,
    Q3 where the outer face meets the abutment's end plane (so the wall closes against the abutment)."""
    north = name[-2] == "N"
    west = name[-1] == "L"
    ax = 1.0 if north else -1.0
    ay = 1.0 if west else -1.0
    y0 = L.width_m + L.abutment_overhang if west else -L.abutment_overhang
    xi0 = L.length_m + L.abutment_back if north else -L.abutment_back
    q0 = L.xy(xi0, y0)
    phi = math.radians(L.wingwall_flare_deg)
    u = np.array([ax * math.cos(phi), ay * math.sin(phi)])
    n_out = np.array([-u[1], u[0]])
    if np.sign(n_out[1]) != ay:
        n_out = -n_out
    q1 = q0 + L.wingwall_length * u
    q2 = q1 + L.wingwall_thickness * n_out
    s = (y0 - q2[1]) / u[1]
    q3 = q2 + s * u
    return np.array([q0, q1, q2, q3])


def wingwall_axis(L: BridgeLayout, name: str) -> np.ndarray:
    """Unit vector (2,) along the wall, from the abutment outward."""
    q = wingwall_footprint(L, name)
    u = q[1] - q[0]
    return u / np.linalg.norm(u)


def _wingwall(L: BridgeLayout, name: str) -> ConvexSolid:
    q = wingwall_footprint(L, name)
    area2 = sum(q[i, 0] * q[(i + 1) % 4, 1] - q[(i + 1) % 4, 0] * q[i, 1] for i in range(4))
    if area2 < 0:
        q = q[::-1]
    A, b = [], []
    for i in range(4):
        a, c = q[i], q[(i + 1) % 4]
        e = c - a
        n = np.array([e[1], -e[0], 0.0])  # outward for a counter-clockwise polygon
        A.append(n)
        b.append(n[:2] @ a)
    u = wingwall_axis(L, name)
    q0 = wingwall_footprint(L, name)[0]
    g = L.wingwall_top_drop / L.wingwall_length
    # top: z + g * (p - q0).u <= top_z
    A.append([g * u[0], g * u[1], 1.0])
    b.append(L.wingwall_top_z + g * (q0 @ u))
    A.append([0.0, 0.0, 1.0])
    b.append(L.wingwall_top_z)
    A.append([0.0, 0.0, -1.0])
    b.append(-L.abutment_base_z)
    return ConvexSolid(np.array(A), np.array(b))


def element_solids(layout: str | BridgeLayout) -> dict[str, Solid]:
    """Each element's design solid (for clipping to the as-built state)."""
    L = get_layout(layout)
    W, Lg = L.width_m, L.length_m
    td, tp = L.deck_thickness, L.end_panel_thickness
    y_sw0, y_sw1 = L.sidewalk_y
    solids: dict[str, Solid] = {
        "Abutment_N": _abutment(L, north=True),
        "Abutment_S": _abutment(L, north=False),
        "BridgeEndPanel_N": slab(L, L.end_panel_xi(north=True), (0.0, W), (-tp, 0.0)),
        "BridgeEndPanel_S": slab(L, L.end_panel_xi(north=False), (0.0, W), (-tp, 0.0)),
        "Deck": slab(L, (0.0, Lg), (0.0, W), (-td, 0.0)),
        "Parapet_E": _parapet(L, east=True),
        "Parapet_W": _parapet(L, east=False),
        "Sidewalk": slab(L, (0.0, Lg), (y_sw0, y_sw1), (0.0, L.sidewalk_height)),
    }
    for name in ("Wingwall_NL", "Wingwall_NR", "Wingwall_SL", "Wingwall_SR"):
        solids[name] = _wingwall(L, name)
    return {name: solids[name] for name in ELEMENT_NAMES}


def design_elements(layout: str | BridgeLayout = "truax") -> dict[str, Mesh]:
    """Element name -> (vertices (V, 3) float64, faces (F, 3) int64), closed, outward-wound, design frame."""
    return {name: solid.mesh() for name, solid in element_solids(layout).items()}


def control_points_design(layout: str | BridgeLayout = "truax") -> np.ndarray:
    """Six well-spread corners of elements complete at the first scan (east half), design frame (6, 3)."""
    L = get_layout(layout)
    hE = parapet_height(L, "Parapet_E")
    pts = [
        [*L.xy(0.0, 0.0), hE],  # Parapet_E, outer top corner, south end
        [*L.xy(L.length_m, 0.0), hE],  # Parapet_E, outer top corner, north end
    ]
    for name in ("Wingwall_SR", "Wingwall_NR"):  # far outer top corner
        q2 = wingwall_footprint(L, name)[2]
        pts.append([q2[0], q2[1], L.wingwall_top_z - L.wingwall_top_drop])
    y = -L.abutment_overhang
    pts.append([*L.xy(L.abutment_seat, y), -L.deck_thickness])  # Abutment_S seat, front top east corner
    pts.append([*L.xy(L.length_m - L.abutment_seat, y), -L.deck_thickness])  # Abutment_N likewise
    return np.array(pts, dtype=np.float64)
