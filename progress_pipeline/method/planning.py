"""Step 8: as-planned POC from the schedule, and the validation difference as-built - as-planned (Table 5.6)."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pandas as pd


def _day(value) -> int:
    return dt.date.fromisoformat(str(value)[:10]).toordinal()


def planned_poc(schedule: pd.DataFrame, element: str, date) -> float | None:
    """The schedule's value on that date; between two scheduled dates, linear in time; after the last, the last;
    before the first, none (the schedule says nothing yet). Dates as datetime.date or ISO strings."""
    rows = schedule[schedule["element"] == element]
    if rows.empty:
        return None
    days = np.array([_day(d) for d in rows["date"]], dtype=float)
    order = np.argsort(days)
    days, values = days[order], rows["planned_poc"].to_numpy(float)[order]
    day = _day(date)
    if day < days[0]:
        return None
    return float(np.interp(day, days, values))


def compare_with_plan(final: pd.DataFrame, schedule: pd.DataFrame) -> pd.DataFrame:
    """Adds planned_poc and difference = poc - planned_poc (NaN where the schedule has no value)."""
    out = final.copy()
    # planned_poc per row, with each element's schedule sorted once (not filtered again for every row)
    curves = {}
    for element, rows in schedule.groupby("element", sort=False):
        days = np.array([_day(d) for d in rows["date"]], dtype=float)
        order = np.argsort(days)
        curves[element] = (days[order], rows["planned_poc"].to_numpy(float)[order])

    def planned_on(element, date):
        if element not in curves:
            return None
        days, values = curves[element]
        day = _day(date)
        return None if day < days[0] else float(np.interp(day, days, values))

    planned = [planned_on(e, d) for e, d in zip(out["element"], out["scan_date"])]
    out["planned_poc"] = pd.array([np.nan if p is None else p for p in planned], dtype="float64")
    out["difference"] = out["poc"] - out["planned_poc"]
    return out
