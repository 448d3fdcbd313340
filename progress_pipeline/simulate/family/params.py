"""The knobs of one bridge site, drawn from a seed: structure, terrain, construction style, scanning, CRS.

Every draw comes from a stream keyed by (seed, purpose) (``stream``), so a knob added later draws from its
own stream and leaves the others as they were. The distribution (docs/accuracy.md repeats it):

| knob | distribution |
|---|---|
| spans | 1 (30 %), 2 (35 %), 3 (20 %), 4 (15 %) |
| superstructure | solid slab (40 %): spans 8-15 m, 0.45-0.75 m deep; girders + deck (60 %): spans 14-28 m, girders 0.8-1.5 m deep at 1.8-3.0 m, deck 0.20-0.25 m |
| total length | at most 80 m (spans scaled down to fit) |
| deck width | 8.5-15 m out to out |
| skew | 0 (30 %), else 5-45 degrees |
| abutments | seat / L (45 %), cantilever with tall stem and footing (30 %), integral / stub (25 %) |
| wingwalls | flared 15-45 degrees (50 %), parallel (30 %), none (20 %); 3-7 m long, top falling 0-1.5 m |
| piers | multi-column bent with cap (60 %: 2-4 columns 0.8-1.2 m across), wall pier (40 %: 0.8-1.2 m thick) |
| approach slabs | both ends, 4.5-7.5 m long, 0.25-0.35 m thick |
| sidewalks | none (35 %), one side (45 %), both (20 %) |
| parapets | both sides (80 %), one side (20 %; a steel railing on the other) |
| terrain | backfill behind wingwalls 0-0.3 m below their tops; approach ground 0.3-2.5 m below grade, cross slope up to 12 % (cut on one side), valley 2-6 m below the soffit, banks 1.5-3 H:1V, a channel 1.5-5 m half-width in one span |
| construction | staged halves under traffic (45 %; stage 1 complete before the first date, the joint at 40-60 % of the width), else new construction |
| pours (sequence.py) | abutments in 1-3 lifts, wingwalls 1-3, piers 2-4 (a bent's cap last), slab spans 1 or 2 pours along, parapets 2-4 and sidewalks 1-2 segments; 1-3 crews; planned waits 0-6 days, delays 0-2 (50 %), 2-8 (30 %), 8-20 days (10 %), early by 0-2 (10 %) |
| formwork | 3-5 cm proud, on the part a pour fills (walls: that lift 40 %, the rest of the height 30 %, full height from the first lift to the last 30 %), up 2-12 days before the pour, stripped 1-5 days after |
| earthwork | pits around substructure being built (to its base, shored 1.5:1), backfill 3-10 days after an end's walls; approach slabs: fill flush with the top (within 2 cm) until 1-4 days before forming on 60 % (from before the first date on half the staged ones), gravel 3-8 cm below the top before forming on 20 %, else sub-grade (0-25 cm deeper) |
| falsework | under slab spans, from 2-6 days before their forms to 7-21 days after the pour |
| clutter | 1-4 spoil piles (55 % against a wingwall's outer face, 20 % beside a pier), pickups, trucks, an excavator or loader by open pits, a crane while girders go up, 5-40 shrubs and trees (half along the channel); railings on 75 % of finished parapets, a steel railing on a bare deck edge, a temporary barrier along a staged joint, a wearing surface at the end on 50 % |
| drive lines | staged: over the open half, plus a side road (40 %); new: one side road (60 %) or both (40 %); over the deck once it is built |
| passes | 1-3 per date |
| range noise | 2-6 cm (1 sigma), one pass noisier (x1.5, at most 6 cm) on 30 % of the bridges |
| outliers | 0.2-1 % of the returns |
| drift | per date, scale 0.5-2 (1 = up to 3 cm, 0.05 deg yaw, 0.02 deg tilt) |
| units | m (40 %), ft (20 %), us-ft (40 %) |
| coordinates | local site grid (25 %), else state plane (ft, us-ft: E 7.4e6-8.4e6, N 2e5-1.4e6 ft) or UTM-like (m: E 3e5-7e5, N 4.0e6-5.5e6) |
| coarse registration | control points (65 %), design already in the scans' CRS, coarse = "none" (35 %) |
| scan files | LAS, LAZ or both mixed (a third each) |
| dates | 5-8, from 0-20 % to 75-110 % of the construction, at least 4 days apart |
| points per epoch | 3000 per metre of the scans' length along the axis (190-390 k on the sets; project.POINTS_PER_METRE) |
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass, replace

import numpy as np

# Stream purposes (never renumber: the bytes of every generated set depend on them).
P_STRUCTURE, P_TERRAIN, P_CONSTRUCTION, P_SCANNING, P_GEOREF = 1, 2, 3, 4, 5
P_SEQUENCE, P_DATES, P_DELAYS, P_EARTHWORK, P_CLUTTER, P_VEGETATION = 10, 11, 12, 13, 14, 15
P_PASS, P_DRIFT, P_CONTROL, P_PASS_POINTS = 20, 21, 22, 23

MAX_LENGTH = 80.0  # m, total length (the virtual cloud and the scoring time grow with it)


def stream(seed: int, purpose: int, *keys: int) -> np.random.Generator:
    """The random stream of one purpose (and sub-keys: a date index, a pass) of one bridge."""
    return np.random.default_rng([int(seed), int(purpose), *(int(k) for k in keys)])


@dataclass(frozen=True)
class BridgeParams:
    """Everything drawn for one bridge. Lengths in metres (the project files use ``units``), angles in degrees."""

    seed: int
    # structure
    spans: tuple[float, ...]
    width: float
    skew_deg: float
    superstructure: str  # slab | girders
    deck_thickness: float  # slab: the whole slab; girders: the deck slab on the girders
    girder_depth: float  # 0 for a slab
    girder_width: float
    girder_count: int
    abutment: str  # seat | cantilever | stub
    abutment_seat: float
    abutment_back: float
    abutment_overhang: float
    abutment_exposed: float  # front face above the ground at its toe
    abutment_embed: float  # base below the ground at its toe
    footing_thickness: float  # cantilever only
    footing_toe: float
    wingwalls: str  # flared | parallel | none
    wingwall_length: float
    wingwall_thickness: float
    wingwall_flare_deg: float
    wingwall_top_drop: float
    pier: str  # bent | wall
    pier_columns: int
    column_diameter: float
    cap_depth: float
    cap_width: float
    cap_inset: float
    pier_wall_thickness: float
    approach_length: float
    approach_thickness: float
    sidewalks: tuple[str, ...]  # subset of ("L", "R"); L is y = width (left driving from the start end)
    sidewalk_width: float
    sidewalk_height: float
    parapets: tuple[str, ...]
    parapet_height: float
    parapet_base: float
    parapet_top: float
    # terrain
    approach_ground: float  # natural ground at the approaches, relative to the road grade (z = 0)
    cross_slope: float  # natural ground rises by this per metre towards +y
    valley_below_soffit: float
    bank_slope: float  # horizontal per vertical
    channel_span: int
    channel_position: float  # 0..1 within that span
    channel_half_width: float
    channel_depth: float
    water_depth: float
    wobble: float
    backfill_below_wall_top: float  # the backfill behind a wingwall stops this far below its top
    # construction
    staged: bool
    stage_side: str  # the half built first (under traffic): "R" (y = 0 side) or "L"
    # scanning
    side_roads: tuple[str, ...]  # haul roads beside the bridge the scanner drives: subset of ("L", "R")
    side_offset: float  # m from the deck edge to the road's centre line
    passes_max: int
    noise: float
    noisy_pass: bool
    outlier_share: float
    drift_scale: float
    n_dates: int
    start_date: dt.date
    # georeference and files
    units: str  # m | ft | us-ft
    crs: str  # local | state-plane | utm
    coarse: str  # control-points | none
    bearing_deg: float
    origin: tuple[float, float, float]  # world position (metres) of the design origin
    scan_format: str  # las | laz | mixed

    @property
    def tan_skew(self) -> float:
        return math.tan(math.radians(self.skew_deg))

    @property
    def length(self) -> float:
        return float(sum(self.spans))

    @property
    def depth(self) -> float:
        """Superstructure depth: deck top (z = 0) to soffit."""
        return self.deck_thickness + self.girder_depth


def _choice(rng: np.random.Generator, options, p=None):
    return options[int(rng.choice(len(options), p=p))]


def _structure(seed: int) -> dict:
    r = stream(seed, P_STRUCTURE)
    n = int(r.choice([1, 2, 3, 4], p=[0.30, 0.35, 0.20, 0.15]))
    superstructure = _choice(r, ("slab", "girders"), p=[0.4, 0.6])
    lo, hi = (8.0, 15.0) if superstructure == "slab" else (14.0, 28.0)
    spans = r.uniform(lo, hi, n)
    if n >= 3:  # end spans a little shorter than the inner ones, as designers balance continuous spans
        spans[0] *= 0.85
        spans[-1] *= 0.85
    if spans.sum() > MAX_LENGTH:
        spans *= MAX_LENGTH / spans.sum()
    spans = tuple(round(float(s), 2) for s in spans)
    longest = max(spans)
    if superstructure == "slab":
        deck = round(float(np.clip(longest / 22.0 + r.uniform(-0.05, 0.08), 0.45, 0.75)), 2)
        girder_depth, girder_width, girder_count = 0.0, 0.0, 0
    else:
        deck = round(float(r.uniform(0.20, 0.25)), 2)
        girder_depth = round(float(np.clip(longest / 20.0 + r.uniform(-0.1, 0.15), 0.8, 1.5)), 2)
        girder_width = round(float(r.uniform(0.45, 0.9)), 2)
    width = round(float(r.uniform(8.5, 15.0)), 2)
    if superstructure == "girders":
        spacing = r.uniform(1.8, 3.0)
        girder_count = max(3, int(round((width - 1.6) / spacing)) + 1)
    skew = 0.0 if r.random() < 0.3 else round(float(r.uniform(5.0, 45.0)), 1)
    abutment = _choice(r, ("seat", "cantilever", "stub"), p=[0.45, 0.30, 0.25])
    exposed = {"seat": (1.0, 2.5), "cantilever": (2.5, 4.5), "stub": (0.3, 0.9)}[abutment]
    wingwalls = _choice(r, ("flared", "parallel", "none"), p=[0.5, 0.3, 0.2])
    flare = round(float(r.uniform(15.0, 45.0)), 1)
    # a flared wall nearly parallel to a skewed abutment's back face is not built: flare + skew <= 70
    if wingwalls == "flared" and flare + skew > 70.0:
        flare = round(70.0 - skew, 1)
        if flare < 12.0:
            wingwalls, flare = "parallel", 0.0
    if wingwalls != "flared":
        flare = 0.0
    n_side = _choice(r, (0, 1, 2), p=[0.35, 0.45, 0.20])
    sidewalks = {0: (), 1: (_choice(r, ("L", "R")),), 2: ("L", "R")}[n_side]
    parapets = ("L", "R") if r.random() < 0.8 else (_choice(r, ("L", "R")),)
    return dict(
        spans=spans,
        width=width,
        skew_deg=skew,
        superstructure=superstructure,
        deck_thickness=deck,
        girder_depth=girder_depth,
        girder_width=girder_width,
        girder_count=girder_count,
        abutment=abutment,
        abutment_seat=round(float(r.uniform(0.8, 1.3) if abutment != "stub" else r.uniform(0.5, 0.8)), 2),
        abutment_back=round(float(r.uniform(0.5, 0.8) if abutment != "stub" else r.uniform(0.8, 1.1)), 2),
        abutment_overhang=round(float(r.uniform(0.2, 0.5)), 2),
        abutment_exposed=round(float(r.uniform(*exposed)), 2),
        abutment_embed=round(float(r.uniform(0.6, 1.2)), 2),
        footing_thickness=round(float(r.uniform(0.8, 1.2)), 2),
        footing_toe=round(float(r.uniform(0.8, 1.5)), 2),
        wingwalls=wingwalls,
        wingwall_length=round(float(r.uniform(3.0, 7.0)), 2),
        wingwall_thickness=round(float(r.uniform(0.30, 0.45)), 2),
        wingwall_flare_deg=flare,
        wingwall_top_drop=round(float(r.uniform(0.0, 1.5)) if r.random() < 0.6 else 0.0, 2),
        pier=_choice(r, ("bent", "wall"), p=[0.6, 0.4]),
        pier_columns=int(r.choice([2, 3, 4], p=[0.35, 0.45, 0.20])),
        column_diameter=round(float(r.uniform(0.8, 1.2)), 2),
        cap_depth=round(float(r.uniform(0.9, 1.2)), 2),
        cap_width=round(float(r.uniform(1.0, 1.4)), 2),
        cap_inset=round(float(r.uniform(0.2, 0.8)), 2),
        pier_wall_thickness=round(float(r.uniform(0.8, 1.2)), 2),
        approach_length=round(float(r.uniform(4.5, 7.5)), 2),
        approach_thickness=round(float(r.uniform(0.25, 0.35)), 2),
        sidewalks=tuple(sorted(sidewalks)),
        sidewalk_width=round(float(r.uniform(1.5, 2.2)), 2),
        sidewalk_height=round(float(r.uniform(0.15, 0.25)), 2),
        parapets=tuple(sorted(parapets)),
        parapet_height=round(float(r.uniform(0.80, 1.10)), 2),
        parapet_base=round(float(r.uniform(0.40, 0.55)), 2),
        parapet_top=round(float(r.uniform(0.22, 0.30)), 2),
    )


def _terrain(seed: int, n_spans: int, spans: tuple[float, ...]) -> dict:
    r = stream(seed, P_TERRAIN)
    channel_span = int(r.integers(n_spans))
    half = float(np.clip(r.uniform(1.5, 5.0), 1.0, 0.3 * spans[channel_span]))
    return dict(
        approach_ground=round(float(-r.uniform(0.3, 2.5)), 2),
        cross_slope=round(float(r.uniform(-0.12, 0.12)), 3),
        valley_below_soffit=round(float(r.uniform(2.0, 6.0)), 2),
        bank_slope=round(float(r.uniform(1.5, 3.0)), 2),
        channel_span=channel_span,
        channel_position=round(float(r.uniform(0.35, 0.65)), 3),
        channel_half_width=round(half, 2),
        channel_depth=round(float(r.uniform(0.6, 1.4)), 2),
        water_depth=round(float(r.uniform(0.2, 0.5)), 2),
        wobble=round(float(r.uniform(0.05, 0.25)), 3),
        backfill_below_wall_top=round(float(stream(seed, P_TERRAIN, 2).uniform(0.0, 0.3)), 2),
    )


def _scanning(seed: int, staged: bool) -> dict:
    r = stream(seed, P_SCANNING)
    if staged:
        side_roads = (_choice(r, ("L", "R")),) if r.random() < 0.4 else ()
    else:
        side_roads = ("L", "R") if r.random() < 0.4 else (_choice(r, ("L", "R")),)
    noise = round(float(r.uniform(0.02, 0.06)), 3)
    return dict(
        side_roads=tuple(sorted(side_roads)),
        side_offset=round(float(r.uniform(3.5, 7.0)), 2),  # beyond the wingwalls' reach (added in design)
        passes_max=int(r.choice([1, 2, 3], p=[0.2, 0.45, 0.35])),
        noise=noise,
        noisy_pass=bool(r.random() < 0.3),
        outlier_share=round(float(r.uniform(0.002, 0.01)), 4),
        drift_scale=round(float(r.uniform(0.5, 2.0)), 2),
        n_dates=int(r.integers(5, 9)),
        start_date=dt.date(2015, 3, 1) + dt.timedelta(days=int(r.integers(0, 365 * 9))),
    )


def _georef(seed: int) -> dict:
    r = stream(seed, P_GEOREF)
    units = _choice(r, ("m", "ft", "us-ft"), p=[0.4, 0.2, 0.4])
    crs = "local" if r.random() < 0.25 else ("utm" if units == "m" else "state-plane")
    if crs == "local":
        origin = (r.uniform(500, 9_000), r.uniform(500, 9_000), r.uniform(20, 400))
    elif crs == "utm":
        origin = (r.uniform(300_000, 700_000), r.uniform(4_000_000, 5_500_000), r.uniform(20, 1_500))
    else:  # state plane, stored in feet: E 7.4e6-8.4e6 ft, N 2e5-1.4e6 ft (Oregon-North-like)
        origin = (r.uniform(2_255_000, 2_560_000), r.uniform(61_000, 427_000), r.uniform(20, 1_500))
    return dict(
        units=units,
        crs=crs,
        coarse="control-points" if r.random() < 0.65 else "none",
        bearing_deg=round(float(r.uniform(0.0, 360.0)), 2),
        origin=tuple(round(float(v), 3) for v in origin),
        scan_format=_choice(r, ("las", "laz", "mixed")),
    )


def draw_params(seed: int, **overrides) -> BridgeParams:
    """The bridge of ``seed``; ``overrides`` replace drawn knobs (tests pin a unit, a coarse mode, a layout)."""
    s = _structure(seed)
    staged = bool(stream(seed, P_CONSTRUCTION).random() < 0.45)
    stage_side = _choice(stream(seed, P_CONSTRUCTION, 1), ("L", "R"))
    params = BridgeParams(
        seed=int(seed),
        **s,
        **_terrain(seed, len(s["spans"]), s["spans"]),
        staged=staged,
        stage_side=stage_side,
        **_scanning(seed, staged),
        **_georef(seed),
    )
    return replace(params, **overrides) if overrides else params
