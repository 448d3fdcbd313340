"""Construction timeline of the demo: the nine scan dates of SPR 811 Table 5.1 and the true state per date.

The true state follows the site notes of Table 5.1 and the as-built values of Table 5.5:

- staged construction: the east (northbound) half of the abutments, end panels and deck, Parapet_E and the
  east wingwalls (NR, SR) are complete at the first scan; the west (southbound) half is built later, so
  these elements are built *across the width*, east first;
- 6/22, 7/06: earthwork for the southbound half (an excavation at the west abutment halves and wingwall
  sites, the west end-panel subgrade cut) and spoil heaped over the east wingwalls, which are complete but
  hidden ("complete but occluded from view");
- 7/13: formwork for both abutments' west halves and for Wingwall_NL/SL; the first lift of Wingwall_SL is
  cast (built along z); gravel is placed on the west end-panel footprints a few cm below the slabs' design
  top (the unwanted overlap of the report's Fig. 6.2);
- 7/24: abutments and wingwalls complete, deck placed; 8/01: end panels complete;
- 8/14: sidewalk complete, formwork for Parapet_W; 8/22: Parapet_W cast over 60 % of its length (south to
  north), forms on the rest; 9/04: Parapet_W complete, railing installed; 10/22: wearing surface (ACWS)
  paved, construction finished, both lanes open.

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

# Earthwork per date (resolved to geometry in scene.py):
#   sb_excavation    pit at the west abutment halves and the NL/SL wingwall sites
#   sb_subgrade_cut  west end-panel footprints excavated below subgrade
#   nb_spoil         spoil heaped over the east wingwalls (NR/SR), hiding them
#   sb_panel_gravel  gravel on the west end-panel footprints a few cm below the design top (Fig. 6.2)
EARTHWORK: dict[dt.date, tuple[str, ...]] = {
    dt.date(2018, 6, 22): ("sb_subgrade_cut", "sb_excavation", "nb_spoil"),
    dt.date(2018, 7, 6): ("sb_subgrade_cut", "sb_excavation", "nb_spoil"),
    dt.date(2018, 7, 13): ("sb_panel_gravel", "sb_excavation"),
}

# Where the contractor's pickup is parked (None: no vehicle).
VEHICLE: dict[dt.date, str | None] = {
    d: ("sb_work_zone" if d <= dt.date(2018, 7, 24) else "sb_approach") for d in DATES
}
VEHICLE[dt.date(2018, 10, 22)] = None

FINISHED = dt.date(2018, 10, 22)  # ACWS paved, both lanes open, construction finished

# Precedence consistent with the construction logic *and* the staged construction: elements of the first
# stage (Parapet_E, Wingwall_NR/SR) were completed while the full-width abutments and deck were partial, so
# "abutment -> east wingwall" and "deck -> Parapet_E" would contradict the site and are not listed.
PRECEDENCE: tuple[tuple[str, str], ...] = (
    ("Abutment_N", "Deck"),
    ("Abutment_S", "Deck"),
    ("Abutment_N", "Wingwall_NL"),
    ("Abutment_S", "Wingwall_SL"),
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
