"""What the asset checks judge, as plain functions of the stored tables (no Dagster): each returns an
``Outcome`` that ``checks.py`` (or the registration asset itself) turns into an ``AssetCheckResult``.

* ``registration_quality``: a date's fine registration against the thresholds it was refused by (RMSE,
  matched pairs) and the pose-quality figures the registration step records, when present.
* ``rules_consistency``: the POC table obeys the rules across dates (never decreasing except where unknown,
  precedence, not above 100) and its plan columns add up (difference = POC - planned, planned = the schedule's).
* ``coverage_confidence``: elements measured from less than ``min_confidence`` of their faces on a date.
* ``scan_cadence``: the newest scan date against the project's expected scan interval.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from collections.abc import Mapping, Sequence

import pandas as pd

from ..method.planning import planned_poc

SHOWN = 12  # problems listed in a check's metadata
# Pose-quality figures of a date's registration row (the registration step's quality gate), shown when present.
POSE_FIGURES = (
    "explained_share",
    "present_share",
    "supported_points",
    "correction_m",
    "correction_deg",
    "trusted_correction_m",
    "best_other_share",
    "best_other_gap_m",
    "weak_support",
    "slid_share",
    "pre_alignment",
)


@dataclasses.dataclass(frozen=True)
class Outcome:
    passed: bool
    summary: str  # one line: what the check found
    metadata: dict = dataclasses.field(default_factory=dict)
    problems: tuple[str, ...] = ()


def _number(value) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(v) else v


def _pose_figures(source: Mapping) -> dict:
    out = {}
    for key in POSE_FIGURES:
        if key in source and source[key] is not None:
            v = source[key]
            out[key] = v if isinstance(v, str) else _number(v)
    out.update({k: _number(v) for k, v in source.items() if k.startswith("gate_") and _number(v) is not None})
    return {k: v for k, v in out.items() if v is not None}


def registration_quality(
    row: Mapping | None, min_matches: int, max_rmse: float, refusal: str | None = None, figures: Mapping | None = None
) -> Outcome:
    """A registered date (``row``: its registration row) or a refused one (``refusal``: the one-line reason,
    ``figures``: what the step measured before refusing)."""
    limits = {"min_matches": min_matches, "max_rmse_m": max_rmse}
    if refusal is not None:
        return Outcome(False, refusal, {**limits, **_pose_figures(figures or {})}, (refusal,))
    rmse, matched = _number(row.get("rmse_m")), _number(row.get("points_matched"))
    problems = []
    if matched is None or matched < min_matches:
        problems.append(f"{matched or 0:.0f} matched pairs, fewer than {min_matches}")
    if rmse is None or rmse > max_rmse:
        problems.append(f"RMSE {rmse if rmse is not None else float('nan'):.3f} m above {max_rmse:.3f} m")
    meta = {"rmse_m": rmse, "points_matched": int(matched or 0), **limits, **_pose_figures(row)}
    summary = "; ".join(problems) or f"RMSE {rmse:.3f} m, {int(matched):,} matched pairs"
    return Outcome(not problems, summary, meta, tuple(problems))


def rules_consistency(
    poc: pd.DataFrame, precedence: Sequence[tuple[str, str]], successor_complete: float, schedule: pd.DataFrame
) -> Outcome:
    """The rules across dates hold in the table as stored (an independent reading of its invariants, not a
    second run of ``method.rules``)."""
    problems: list[str] = []
    if poc.empty:
        return Outcome(True, "no scan date yet", {"cells": 0})
    table = poc.sort_values(["element", "scan_date"])
    for element, rows in table.groupby("element", sort=True):
        known = rows.dropna(subset=["poc"])
        drops = known[known["poc"].diff() < 0]
        for _, r in drops.iterrows():
            problems.append(f"{element} decreases to {r['poc']:.0f} on {r['scan_date']}")
    bad_range = table[(table["poc"] < 0) | (table["poc"] > 100)]
    problems += [f"{r.element} on {r.scan_date}: POC {r.poc:.0f} outside 0-100" for r in bad_range.itertuples()]
    below_raw = table[table["poc"].notna() & table["poc_raw"].notna() & (table["poc"] < table["poc_raw"])]
    problems += [
        f"{r.element} on {r.scan_date}: POC {r.poc:.0f} below the day's own {r.poc_raw:.0f}"
        for r in below_raw.itertuples()
    ]
    cell = {(r.element, r.scan_date): r.poc for r in table.itertuples()}
    for predecessor, successor in precedence:
        for date in sorted(table["scan_date"].unique()):
            succ, pred = cell.get((successor, date)), cell.get((predecessor, date))
            if succ is not None and not math.isnan(succ) and succ > successor_complete and pred != 100.0:
                problems.append(
                    f"{successor} at {succ:.0f} % on {date} but its predecessor {predecessor} at "
                    f"{'unknown' if pred is None or math.isnan(pred) else f'{pred:.0f}'} (rule b: 100)"
                )
    both = table["poc"].notna() & table["planned_poc"].notna()
    wrong = table[both & ((table["difference"] - (table["poc"] - table["planned_poc"])).abs() > 1e-9)]
    problems += [
        f"{r.element} on {r.scan_date}: difference {r.difference} != POC - planned" for r in wrong.itertuples()
    ]
    dangling = table[~both & table["difference"].notna()]
    problems += [f"{r.element} on {r.scan_date}: a difference without both POC and plan" for r in dangling.itertuples()]
    for r in table.itertuples():
        expected = planned_poc(schedule, r.element, r.scan_date) if len(schedule) else None
        stored = _number(r.planned_poc)
        if (expected is None) != (stored is None) or (expected is not None and abs(expected - stored) > 1e-9):
            problems.append(f"{r.element} on {r.scan_date}: planned {stored} but the schedule says {expected}")
    meta = {
        "cells": len(table),
        "unknown_cells": int(table["poc"].isna().sum()),
        "precedence_pairs": len(precedence),
        "successor_complete": successor_complete,
    }
    summary = f"{len(problems)} inconsistencies" if problems else f"{len(table)} cells consistent with the rules"
    return Outcome(not problems, summary, meta, tuple(problems))


def coverage_confidence(raw: pd.DataFrame, min_confidence: float) -> Outcome:
    """Elements of one date measured from less than ``min_confidence`` of their faces (occluded ones
    included: their POC is carried, not measured)."""
    if "confidence" not in raw.columns:
        return Outcome(True, "the method reports no confidence (spr811)", {"min_confidence": min_confidence})
    low = raw[raw["confidence"].astype(float) < min_confidence]
    status = low["status"] if "status" in low.columns else [""] * len(low)
    problems = tuple(
        f"{e}: {c:.2f} of its faces seen" + (f" ({s})" if s else "")
        for e, c, s in zip(low["element"], low["confidence"].astype(float), status)
    )
    meta = {
        "min_confidence": min_confidence,
        "elements": len(raw),
        "below": len(low),
        "lowest": float(raw["confidence"].astype(float).min()) if len(raw) else None,
    }
    summary = f"{len(low)} of {len(raw)} elements below {min_confidence:.2f} confidence" if len(low) else "all above"
    return Outcome(not problems, summary, meta, problems)


def scan_cadence(dates: Sequence[str], today: dt.date, every_days: int) -> Outcome:
    """Overdue when the newest scan date is more than ``every_days`` before ``today`` (0: no expectation)."""
    newest = max(dates) if dates else None
    age = (today - dt.date.fromisoformat(newest)).days if newest else None
    meta = {"scan_every_days": every_days, "newest_scan": newest or "none", "days_since": age, "today": str(today)}
    if every_days <= 0:
        return Outcome(True, "no scan cadence set ([monitoring] scan_every_days)", meta)
    if newest is None:
        return Outcome(False, f"no scan yet; one expected every {every_days} days", meta, ("no scan yet",))
    if age > every_days:
        problem = f"overdue: newest scan {newest}, {age} days ago (expected every {every_days} days)"
        return Outcome(False, problem, meta, (problem,))
    return Outcome(True, f"newest scan {newest}, {age} days ago (every {every_days} days expected)", meta)
