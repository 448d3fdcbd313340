"""Construction timeline of the demo: the nine scan dates of SPR 811 Table 5.1 and the true state per date.

The true state follows the site notes of Table 5.1 and the as-built values of Table 5.5 - what the report's
method, which measures only an element's top face, read on the real scans - so that the report's method run
on the demo reads what it read at Truax Creek, where the report's text allows it:

- staged construction: the east (northbound) half of the abutments, end panels and deck, Parapet_E and the
  east wingwalls (NR, SR) are complete at the first scan; the west (southbound) half is built later, so
  these elements are built *across the width*, east first. The east wingwalls' tops are in the open, their
  faces hidden by the backfill behind them and facing away from the road ("complete but occluded from
  view"; read 100 % from the first date);
- 6/22, 7/06: earthwork for the southbound half: an excavation at the west abutment halves and wingwall
  sites, the west end-panel footprints cut below subgrade and the southbound half of the approach roadway
  next to them removed (rebuilt with the end panels);
- 7/13: formwork for the stems of both abutments' west halves (their backwalls are cast once the beams are
  set) and for Wingwall_NL/SL; the first lift of Wingwall_SL is cast (built along z); the end-panel
  footprints graded to the slabs' subgrade (the overlap with their bottom face, Fig. 6.2);
- 7/24: abutments and wingwalls complete, deck placed; 8/01: end panels complete, approach repaved;
- 8/14: sidewalk complete, the first Parapet_W forms set; 8/22: Parapet_W cast over 60 % of its length
  (south to north), forms on the next 12 %; 9/04: Parapet_W complete, railing installed; 10/22: wearing
  surface (ACWS) paved, construction finished, both lanes open.

The truth is the fraction of each element actually present, measured along the direction it is built.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

import pandas as pd

from .bridge import ELEMENT_NAMES

DATES: tuple[dt.date, ...] = (
    dt.date(2018, 6, 22),
    dt.date(2018, 7, 6),
    dt.date(2018, 7, 13),
    dt.date(2018, 7, 24),
    dt.date(2018, 8, 1),
    dt.date(2018, 8, 14),
    dt.date(2018, 8, 22),
    dt.date(2018, 9, 4),
    dt.date(2018, 10, 22),
)

# Table 5.1: number of passes and site notes.
PASSES: tuple[int, ...] = (3, 3, 2, 3, 2, 2, 2, 2, 2)
SITE_NOTES: tuple[str, ...] = (
    "Northbound lane completed and traffic operating normally, earthwork in progress for the construction "
    "southbound lane. Completed elements: North and South abutment, and two wing walls under the northbound "
    "lane complete but occluded from view",
    "Earthwork on the southbound lane still in progress",
    "Formwork for the abutments (north and south) and wing walls under the southbound lane was set up",
    "Abutments and wing walls completed, deck placed on southbound lane",
    "Deck and end panels complete",
    "Sidewalk complete and formwork for parapet setup",
    "Parapet still under construction",
    "Parapet complete and railing installed",
    "Asphalt Concrete Wearing Surface (ACWS) completed and construction finished",
)

# Table 5.4: as-planned POC (%), one row per element in Table order, one column per date.
PLANNED: dict[str, tuple[int, ...]] = {
    "Abutment_N": (30, 30, 50, 100, 100, 100, 100, 100, 100),
    "Abutment_S": (30, 30, 50, 100, 100, 100, 100, 100, 100),
    "BridgeEndPanel_N": (30, 30, 30, 30, 100, 100, 100, 100, 100),
    "BridgeEndPanel_S": (30, 30, 30, 30, 100, 100, 100, 100, 100),
    "Deck": (30, 30, 30, 100, 100, 100, 100, 100, 100),
    "Parapet_E": (100, 100, 100, 100, 100, 100, 100, 100, 100),
    "Parapet_W": (0, 0, 0, 0, 0, 50, 50, 100, 100),
    "Sidewalk": (0, 0, 0, 0, 0, 100, 100, 100, 100),
    "Wingwall_NL": (0, 0, 0, 100, 100, 100, 100, 100, 100),
    "Wingwall_NR": (100, 100, 100, 100, 100, 100, 100, 100, 100),
    "Wingwall_SL": (0, 0, 0, 100, 100, 100, 100, 100, 100),
    "Wingwall_SR": (100, 100, 100, 100, 100, 100, 100, 100, 100),
}

# Direction each element is built along: "across" = +y (east half first), "along" = +x (south to north),
# "lifts" = +z (bottom up).
DIRECTIONS: dict[str, str] = {
    "Abutment_N": "across",
    "Abutment_S": "across",
    "BridgeEndPanel_N": "across",
    "BridgeEndPanel_S": "across",
    "Deck": "across",
    "Parapet_E": "along",
    "Parapet_W": "along",
    "Sidewalk": "along",
    "Wingwall_NL": "lifts",
    "Wingwall_NR": "lifts",
    "Wingwall_SL": "lifts",
    "Wingwall_SR": "lifts",
}
DIRECTION_VECTORS: dict[str, tuple[float, float, float]] = {
    "across": (0.0, 1.0, 0.0),
    "along": (1.0, 0.0, 0.0),
    "lifts": (0.0, 0.0, 1.0),
}

# True built fraction (0..1) along the element's direction, per date. The stage joints of the first
# (northbound) stage sit at slightly different offsets per element, as construction joints do.
BUILT: dict[str, tuple[float, ...]] = {
    "Abutment_N": (0.33, 0.33, 0.33, 1, 1, 1, 1, 1, 1),
    "Abutment_S": (0.35, 0.35, 0.35, 1, 1, 1, 1, 1, 1),
    "BridgeEndPanel_N": (0.36, 0.36, 0.36, 0.36, 1, 1, 1, 1, 1),
    "BridgeEndPanel_S": (0.35, 0.35, 0.35, 0.35, 1, 1, 1, 1, 1),
    "Deck": (0.34, 0.34, 0.34, 1, 1, 1, 1, 1, 1),
    "Parapet_E": (1, 1, 1, 1, 1, 1, 1, 1, 1),
    "Parapet_W": (0, 0, 0, 0, 0, 0, 0.60, 1, 1),
    "Sidewalk": (0, 0, 0, 0, 0, 1, 1, 1, 1),
    "Wingwall_NL": (0, 0, 0, 1, 1, 1, 1, 1, 1),
    "Wingwall_NR": (1, 1, 1, 1, 1, 1, 1, 1, 1),
    "Wingwall_SL": (0, 0, 0.40, 1, 1, 1, 1, 1, 1),
    "Wingwall_SR": (1, 1, 1, 1, 1, 1, 1, 1, 1),
}

# Elements standing in formwork on a date (forms on the part not yet cast; full height for walls in lifts).
FORMWORK: dict[dt.date, tuple[str, ...]] = {
    dt.date(2018, 7, 13): ("Abutment_N", "Abutment_S", "Wingwall_NL", "Wingwall_SL"),
    dt.date(2018, 8, 14): ("Parapet_W",),
    dt.date(2018, 8, 22): ("Parapet_W",),
}
# How far along its build direction an element's forms reach on a date (default: to its end). Parapet_W: on
# 8/14 "formwork for parapet setup" (Table 5.1) had just begun - the report's top-face method read 3 %
# (Table 5.5), where forms along the whole length would have read as its top, as the wingwalls' forms did on
# 7/13 (100 / 84 %); by 8/22 "most of the formwork and reinforcement bars had already been set up" (section
# 5.2): forms beyond the cast 60 % up to 72 %, none yet on the north end (read 70 %).
FORM_REACH: dict[dt.date, dict[str, float]] = {
    dt.date(2018, 8, 14): {"Parapet_W": 0.04},
    dt.date(2018, 8, 22): {"Parapet_W": 0.72},
}
# Elements whose forms stand only around their stem, up to the bearing seat: the abutments' west halves on
# 7/13. The backwall above the seat is formed and cast once the southbound box beams are set (deck placed and
# abutments complete on 7/24, Table 5.1), as the backwalls of precast-beam bridges are. The report's top-face
# method read the abutments 35 %, the deck 34 % and the end panels 36 / 35 % on 7/13 as on 7/06 (Table 5.5):
# whatever forms stood, none stood at the backwalls' top, at grade beside the deck ends and the end panels.
FORMED_TO_SEAT: tuple[str, ...] = ("Abutment_N", "Abutment_S")

# Earthwork per date (resolved to geometry in scene.py):
#   sb_excavation    pit at the west abutment halves and the NL/SL wingwall sites
#   sb_subgrade_cut  west end-panel footprints, the southbound approach next to them and a working margin
#                    beside their west edges, cut below the slabs' subgrade
#   sb_subgrade      the same graded to the subgrade - the slabs' bottom face - until they are cast: the
#                    "unwanted overlap" of the virtual end panels with the 7/13 scan (Fig. 6.2) is of their
#                    bottom face; the report's top-face method read them 36 / 35 % on 7/13 and 7/24 as before
#                    (Table 5.5), so nothing stood at their top level (the shoulder beside them included)
#   sb_approach_cut  the southbound half of the approach roadway next to the end panels removed, to be rebuilt
#                    with them ("earthwork in progress for the southbound lane", Table 5.1); it is paved
#                    again once the end panels are complete (8/01). The report's end panels read 35-36 % on
#                    the four dates before (Table 5.5): nothing stood at their top beside the west halves.
# The east wingwalls (NR, SR) are not buried: "complete but occluded from view" (Table 5.1, 6/22) is what the
# backfill behind them and their outward-facing outer faces do; their tops are in the open, and the report's
# top-face method read them 100 % on every date (Table 5.5), which no rule could give an unseen element on the
# first date (none of their successors was above 80 %).
EARTHWORK: dict[dt.date, tuple[str, ...]] = {
    dt.date(2018, 6, 22): ("sb_subgrade_cut", "sb_excavation", "sb_approach_cut"),
    dt.date(2018, 7, 6): ("sb_subgrade_cut", "sb_excavation", "sb_approach_cut"),
    dt.date(2018, 7, 13): ("sb_subgrade", "sb_excavation", "sb_approach_cut"),
    dt.date(2018, 7, 24): ("sb_subgrade", "sb_approach_cut"),
}

# Where the contractor's pickup is parked (None: no vehicle).
VEHICLE: dict[dt.date, str | None] = {
    d: ("sb_work_zone" if d <= dt.date(2018, 7, 24) else "sb_approach") for d in DATES
}
VEHICLE[dt.date(2018, 10, 22)] = None

FINISHED = dt.date(2018, 10, 22)  # ACWS paved, both lanes open, construction finished

# Precedence consistent with the construction logic *and* the staged construction: elements of the first
# stage (Parapet_E, Wingwall_NR/SR) were completed while the full-width abutments and deck were partial, so
# "abutment -> east wingwall" and "deck -> Parapet_E" would contradict the site and are not listed. Nor is
# "abutment -> west wingwall": the west wingwalls were formed and completed with the abutments' west halves
# (Table 5.1, 7/13 and 7/24), and the report's own table has Wingwall_NL at 100 % and Wingwall_SL at 84 % on
# 7/13 with both abutments at 35 % (Table 5.5), which its rule 3 (section 4.1.2.3) would have made 100 %.
PRECEDENCE: tuple[tuple[str, str], ...] = (
    ("Abutment_N", "Deck"),
    ("Abutment_S", "Deck"),
    ("Abutment_N", "BridgeEndPanel_N"),
    ("Abutment_S", "BridgeEndPanel_S"),
    ("Wingwall_NL", "BridgeEndPanel_N"),
    ("Wingwall_NR", "BridgeEndPanel_N"),
    ("Wingwall_SL", "BridgeEndPanel_S"),
    ("Wingwall_SR", "BridgeEndPanel_S"),
    ("Deck", "BridgeEndPanel_N"),
    ("Deck", "BridgeEndPanel_S"),
    ("Deck", "Sidewalk"),
    ("Sidewalk", "Parapet_W"),
)


@dataclass(frozen=True)
class SiteState:
    """What stands on site on one scan date."""

    date: dt.date
    built: dict[str, float]  # element -> fraction 0..1 along its direction
    formwork: tuple[str, ...]
    form_reach: dict[str, float]  # element -> fraction along its direction the forms reach (absent: to the end)
    earthwork: tuple[str, ...]
    railings: tuple[str, ...]  # parapets carrying a railing (not part of the design model)
    acws: bool  # asphalt wearing surface paved over deck and end panels
    vehicle: str | None
    southbound_open: bool  # passes may use the southbound lane

    @property
    def key(self) -> str:
        return self.date.isoformat()


def as_date(value: dt.date | str) -> dt.date:
    if isinstance(value, dt.datetime):
        return value.date()
    if isinstance(value, dt.date):
        return value
    return dt.date.fromisoformat(str(value))


def date_index(date: dt.date | str) -> int:
    d = as_date(date)
    try:
        return DATES.index(d)
    except ValueError:
        raise ValueError(
            f"{d} is not a scan date of the demo; expected one of {', '.join(x.isoformat() for x in DATES)}"
        ) from None


def site_state(date: dt.date | str) -> SiteState:
    i = date_index(date)
    d = DATES[i]
    built = {name: float(BUILT[name][i]) for name in ELEMENT_NAMES}
    railings = ("Parapet_E",) + (("Parapet_W",) if built["Parapet_W"] >= 1 else ())
    return SiteState(
        date=d,
        built=built,
        formwork=FORMWORK.get(d, ()),
        form_reach=FORM_REACH.get(d, {}),
        earthwork=EARTHWORK.get(d, ()),
        railings=railings,
        acws=d >= FINISHED,
        vehicle=VEHICLE[d],
        southbound_open=d >= FINISHED,
    )


def truth_table(dates=None) -> pd.DataFrame:
    """True POC (%) per element and date: columns element, date (datetime.date), true_poc, direction."""
    chosen = DATES if dates is None else tuple(as_date(d) for d in dates)
    rows = []
    for d in chosen:
        i = date_index(d)
        for name in ELEMENT_NAMES:
            rows.append((name, d, round(100.0 * BUILT[name][i], 1), DIRECTIONS[name]))
    return pd.DataFrame(rows, columns=["element", "date", "true_poc", "direction"])


def schedule_table() -> pd.DataFrame:
    """Table 5.4 as element, date (datetime.date), planned_poc (%)."""
    rows = [(name, d, float(PLANNED[name][i])) for name in ELEMENT_NAMES for i, d in enumerate(DATES)]
    return pd.DataFrame(rows, columns=["element", "date", "planned_poc"])


def precedence_pairs() -> list[tuple[str, str]]:
    return list(PRECEDENCE)
