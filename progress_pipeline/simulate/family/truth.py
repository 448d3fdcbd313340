"""Ground truth of a family site: true POC, the cell's category, schedule and precedence tables.

true_poc is the fraction of the element actually built, measured along the direction it is built (lifts:
upward; across: from the half built first; along: from the end the pours start at), as the demo's.

Every cell (element, date) gets ONE category, the first of these that applies:

1. ``forms``              formwork stands on the element that date and it is not complete (forms set before
                          a pour, or not yet stripped after one: a part cast inside them, a part still empty)
2. ``other``              complete, but its forms not yet stripped
3. ``fill-flush``         an approach slab not complete whose unbuilt part has fill or gravel within
                          FILL_FLUSH_MAX (0.10 m) below its design top (flush with it)
4. ``not-started``        true POC 0
5. ``partial-lifts``      partly built in lifts (built upward: walls, piers, abutments of a new bridge)
6. ``partial-slab``       partly built along a horizontal direction (staged halves of decks, slabs,
                          girders, approach slabs, abutments and piers; parapets and sidewalks in segments)
7. ``complete-screened``  complete, and at least SCREENED_AT (30 %) of the face area its date's drives would
                          see were it standing alone is hidden by something else on site (ground, fill,
                          spoil, neighbours, vehicles, vegetation, falsework: ``screened_share``,
                          visibility.py)
8. ``complete``           complete and in the open

Columns of truth.csv beyond the demo's (element, date, true_poc, direction, volume_fraction): kind,
category, screened_share and top_share (the share of the area seen that lies on upward faces: a wall
"seen from above" has a high one).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..geometry import mesh_volume
from .design import Design, clipped_parts
from .sequence import FILL_FLUSH_MAX, Sequence
from .site import SiteDate
from .terrain import fill_below_top

CATEGORIES = (
    "forms",
    "other",
    "fill-flush",
    "not-started",
    "partial-lifts",
    "partial-slab",
    "complete-screened",
    "complete",
)
SCREENED_AT = 0.30


def category(design: Design, sequence: Sequence, state: SiteDate, name: str, screened_share: float) -> str:
    built = state.built[name]
    if name in state.forms:
        return "forms" if built < 1.0 else "other"
    el = design.elements[name]
    if el.kind == "approach" and built < 1.0:
        below = fill_below_top(sequence, name, state.day)
        if below is not None and below <= FILL_FLUSH_MAX:
            return "fill-flush"
    if built <= 0.0:
        return "not-started"
    if built < 1.0:
        return "partial-lifts" if sequence.plans[name].direction == "lifts" else "partial-slab"
    if np.isfinite(screened_share) and screened_share >= SCREENED_AT:
        return "complete-screened"
    return "complete"


def volume_fraction(design: Design, sequence: Sequence, name: str, fraction: float) -> float:
    if fraction <= 0:
        return 0.0
    el = design.elements[name]
    full = sum(mesh_volume(*part.mesh()) for part in el.parts)
    part = sum(
        mesh_volume(*s.mesh()) for s in clipped_parts(el, np.asarray(sequence.plans[name].vector), 0.0, fraction)
    )
    return part / full


def truth_rows(design: Design, sequence: Sequence, state: SiteDate, screening: dict) -> list[dict]:
    rows = []
    for name, el in design.elements.items():
        share, top, _ = screening[name]
        f = state.built[name]
        rows.append(
            {
                "element": name,
                "date": state.key,
                "true_poc": round(100.0 * f, 1),
                "direction": sequence.plans[name].direction,
                "volume_fraction": round(volume_fraction(design, sequence, name, f), 4),
                "kind": el.kind,
                "category": category(design, sequence, state, name, share),
                "screened_share": round(float(share), 3) if np.isfinite(share) else float("nan"),
                "top_share": round(float(top), 3) if np.isfinite(top) else float("nan"),
            }
        )
    return rows


def schedule_table(design: Design, sequence: Sequence) -> pd.DataFrame:
    """Planned POC (%) per element and date, in steps of 10 % (a schedule's resolution, as Table 5.4)."""
    rows = []
    for name in design.elements:
        plan = sequence.plans[name]
        for day, date in zip(sequence.days, sequence.dates):
            rows.append((name, date.isoformat(), int(round(10.0 * plan.planned_built(day)) * 10)))
    return pd.DataFrame(rows, columns=["element", "date", "planned_poc"])


def precedence_table(sequence: Sequence) -> pd.DataFrame:
    """The structural precedence pairs the method's rule (b) may rely on: in both the actual and the planned
    sequence the successor passes 80 % only after the predecessor is complete. (A staged first-stage wall
    complete beside a half-built abutment breaks 'abutment -> wingwall': such pairs are left out.)"""
    keep = []
    for a, b in sequence.predecessors:
        pa, pb = sequence.plans[a], sequence.plans[b]
        done_actual = pa.complete
        done_planned = min((p.planned for p in pa.pours if p.fraction >= 1.0), default=float("inf"))
        if pb.reaches(0.8) >= done_actual and pb.reaches(0.8, planned=True) >= done_planned:
            keep.append((a, b))
    return pd.DataFrame(keep, columns=["predecessor", "successor"])


# The situations issue 13 found the method failing on, as conditions on a bridge's truth table.
PATTERNS: dict[str, str] = {
    "wingwall-complete-first-date-screened": "a wingwall complete from the first date, partly screened",
    "parapet-not-started": "a parapet not started, in the open (screened share < 30 %)",
    "approach-fill-flush": "an approach slab not started, fill flush with its top",
    "early-half-built-in-forms": "an abutment or wingwall half built and in forms on one of the first three dates",
    "pier-in-lifts": "a pier built in lifts, partly built",
    "wingwall-seen-from-above": "a complete wingwall seen mostly from above (screened >= 30 %, top share >= 50 %)",
    "not-started-early": "elements not started on the first date, in the open",
}


def patterns_present(truth: pd.DataFrame) -> dict[str, int]:
    """Pattern -> number of cells of a bridge's truth table (truth.csv) showing it."""
    return {name: int(mask.sum()) for name, mask in pattern_masks(truth).items()}


def pattern_masks(truth: pd.DataFrame) -> dict[str, pd.Series]:
    """Pattern -> which cells of a bridge's truth table (columns of truth.csv) show it."""
    rank = truth["date"].rank(method="dense")
    first = rank == 1
    partial = (truth["true_poc"] > 0) & (truth["true_poc"] < 100)
    complete = truth["true_poc"] == 100
    wall = truth["kind"] == "wingwall"
    masks = {
        "wingwall-complete-first-date-screened": wall & first & (truth["category"] == "complete-screened"),
        "parapet-not-started": (truth["kind"] == "parapet")
        & (truth["category"] == "not-started")
        & (truth["screened_share"] < SCREENED_AT),
        "approach-fill-flush": (truth["kind"] == "approach")
        & (truth["category"] == "fill-flush")
        & (truth["true_poc"] == 0),
        "early-half-built-in-forms": truth["kind"].isin(["abutment", "wingwall"])
        & (truth["category"] == "forms")
        & partial
        & (rank <= 3),
        "pier-in-lifts": (truth["kind"] == "pier") & (truth["direction"] == "lifts") & partial,
        "wingwall-seen-from-above": wall
        & complete
        & (truth["screened_share"] >= SCREENED_AT)
        & (truth["top_share"] >= 0.5),
        "not-started-early": first & (truth["category"] == "not-started") & (truth["screened_share"] < SCREENED_AT),
    }
    return masks
