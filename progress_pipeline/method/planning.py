"""Step 8: as-planned POC from the schedule, and the validation difference as-built - as-planned (Table 5.6)."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pandas as pd


def day_ordinal(value) -> int:
    """A date (datetime.date or ISO string, time ignored) as its proleptic ordinal."""
    return dt.date.fromisoformat(str(value)[:10]).toordinal()


def schedule_curves(schedule: pd.DataFrame) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per element, its scheduled (day ordinals, planned %) sorted by day (one row per element and date)."""
    curves = {}
    for element, rows in schedule.groupby("element", sort=False):
        days = np.array([day_ordinal(d) for d in rows["date"]], dtype=float)
        order = np.argsort(days, kind="stable")
        curves[element] = (days[order], rows["planned_poc"].to_numpy(float)[order])
    return curves


def _planned_on(curve: tuple[np.ndarray, np.ndarray] | None, date) -> float | None:
    """Between two scheduled dates, linear in time; after the last, the last; before the first, none."""
    if curve is None:
        return None
    days, values = curve
    day = day_ordinal(date)
    return None if day < days[0] else float(np.interp(day, days, values))


def planned_poc(schedule: pd.DataFrame, element: str, date) -> float | None:
    """The schedule's value on that date; between two scheduled dates, linear in time; after the last, the last;
    before the first, none (the schedule says nothing yet). Dates as datetime.date or ISO strings."""
    return _planned_on(schedule_curves(schedule[schedule["element"] == element]).get(element), date)


def compare_with_plan(final: pd.DataFrame, schedule: pd.DataFrame) -> pd.DataFrame:
    """Adds planned_poc and difference = poc - planned_poc (NaN where the schedule has no value)."""
    out = final.copy()
    curves = schedule_curves(schedule)  # each element's schedule sorted once, not filtered again per row
    planned = [_planned_on(curves.get(e), d) for e, d in zip(out["element"], out["scan_date"])]
    out["planned_poc"] = pd.array([np.nan if p is None else p for p in planned], dtype="float64")
    out["difference"] = out["poc"] - out["planned_poc"]
    return out
