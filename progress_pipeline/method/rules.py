"""Step 7: the rules across scan dates (report 4.1.2.3).

(a) POC never decreases: an element once seen complete may be occluded later.
(b) Precedence: when an element's POC exceeds the threshold (80 %), its predecessors are set to 100 %
    (applied transitively: a predecessor set to 100 % completes its own predecessors too).
(c) An element not detected keeps max(0, its existing POC).
(d) Beyond the report: an element the method reports *occluded* (nothing of it could be seen) before any
    date has observed it has no POC yet - unknown (NaN), not 0 %: nobody saw it, built or not. Methods
    that cannot tell occlusion (spr811) never report it, so their tables are the report's.
(e) Beyond the report: an element the method reports *in forms* (formwork around it, none of its concrete
    showing) has no POC on that date - unknown (NaN): the forms are there to be filled, so neither its last
    value nor 0 % can be read through them. What is known is kept for the dates after; an element complete
    (or set complete by precedence) stays complete. An element *occluded* on the dates after it stood in forms,
    not seen since, is unknown too: what was cast inside the forms meanwhile nobody saw (bridge layout
    long-skewed: wingwalls in forms on 07-13, hidden on 07-24 when complete, read 0 from 06-22).
(f) Beyond the report: an element unknown on a date by rule (d) - never observed - that rests on a predecessor
    (``supports``: the precedence pairs along the load path, ``resting.resting_pairs``) known to stand below
    ``predecessor_started`` that date, or itself not started by this rule, is not started (0 %) that date: it
    cannot stand on what is not there (a sidewalk on an unpoured deck, a deck on girders not yet set). Only that
    date's cell (its status becomes *not-started*): what the element is on a later date is its own
    observation's. Pairs off the load path (a wingwall before the approach slab beside it) say nothing here: a
    builder may start either first.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import pandas as pd

from ..model import IN_FORMS, NOT_STARTED, OCCLUDED


def apply_rules(
    raw: pd.DataFrame,
    elements: Sequence[str],
    precedence: Sequence[tuple[str, str]],
    successor_complete: float = 80.0,
    predecessor_started: float | None = None,
    supports: Sequence[tuple[str, str]] = (),
) -> pd.DataFrame:
    """``raw``: element, scan_date, poc_raw (NaN when not detected), detected, optionally status. Returns it
    with a ``poc`` column (NaN: not observed yet, rule d, or in forms that date, rule e), ordered by date then
    element order."""
    dates = sorted(raw["scan_date"].unique())
    # (date, element) -> (detected, poc_raw, status), looked up once per cell (a dict, not a pandas .loc per cell)
    statuses = raw["status"] if "status" in raw.columns else [""] * len(raw)
    measured_of = {
        key: (bool(detected), poc_raw, status)
        for key, detected, poc_raw, status in zip(
            zip(raw["scan_date"], raw["element"]), raw["detected"], raw["poc_raw"], statuses
        )
    }
    if len(measured_of) != len(raw):
        raise ValueError("raw POC holds more than one row for an element and scan date")
    current: dict[str, float | None] = dict.fromkeys(elements)  # None: not observed yet
    formed_unseen: set[str] = set()  # in forms on a date, not observed since (rule e)
    rows, inferred = [], set()
    for date in dates:
        in_forms = set()
        for element in elements:
            detected, poc_raw, status = measured_of.get((date, element), (False, None, ""))
            if status == IN_FORMS:
                in_forms.add(element)
                formed_unseen.add(element)
            elif status != OCCLUDED:
                formed_unseen.discard(element)  # observed (built, or seen empty) again
            if detected:
                measured = float(poc_raw)
            elif status in (OCCLUDED, IN_FORMS):
                measured = None  # rules (d), (e): no observation, keep what is known (possibly nothing)
            else:
                measured = 0.0
            if measured is not None:
                current[element] = max(current[element] or 0.0, measured)  # rules (a) and (c)
        changed = True
        while changed:  # rule (b), to a fixed point
            changed = False
            for predecessor, successor in precedence:
                if (current[successor] or 0.0) > successor_complete and (current[predecessor] or 0.0) < 100.0:
                    current[predecessor] = 100.0
                    changed = True
        not_started = _not_started(current, in_forms, supports, predecessor_started)
        for e in elements:
            hidden_since_forms = e in formed_unseen and e not in in_forms  # occluded every date since its forms
            unknown = current[e] is None or ((e in in_forms or hidden_since_forms) and current[e] < 100.0)  # (d), (e)
            poc = 0.0 if e in not_started else (math.nan if unknown else current[e])  # (f)
            rows.append({"scan_date": date, "element": e, "poc": poc})
        inferred.update((date, e) for e in not_started)
    final = pd.DataFrame(rows)
    merged = final.merge(raw, on=["scan_date", "element"], how="left")
    merged["detected"] = merged["detected"].fillna(False).astype(bool)
    if inferred and "status" in merged.columns:
        by_rule_f = [(d, e) in inferred for d, e in zip(merged["scan_date"], merged["element"])]
        merged.loc[by_rule_f, "status"] = NOT_STARTED
    return merged[
        ["element", "scan_date", "poc", "poc_raw", "detected"]
        + [c for c in raw.columns if c not in ("element", "scan_date", "poc_raw", "detected")]
    ]


def _not_started(
    current: dict[str, float | None],
    in_forms: set[str],
    supports: Sequence[tuple[str, str]],
    predecessor_started: float | None,
) -> set[str]:
    """Rule (f): the never-observed elements resting on one not started on this date, to a fixed point."""
    out: set[str] = set()
    if predecessor_started is None:
        return out
    changed = True
    while changed:
        changed = False
        for predecessor, successor in supports:
            if current[successor] is not None or successor in in_forms or successor in out:
                continue
            value = current[predecessor]
            if predecessor in out or (
                value is not None and predecessor not in in_forms and value < predecessor_started
            ):
                out.add(successor)
                changed = True
    return out
