"""Measured progress per task of the project's task schedule (IFC work schedule, P6, MS Project), and
``schedule_update.csv``: the columns a P6 or MS Project progress import maps.

A task's completion on a scan date comes from the measured POC of the elements it produces: an element's POC is
spread over its tasks in their planned order, each holding its share of the element's task-days (the same
weights its planned POC is built from), so a 30 % abutment whose 3-day first stage weighs 30 % has that stage
complete and the later ones not started. POC at or above model.COMPLETE_AT reads as complete; an unknown POC
(occluded before first seen, in forms) keeps the element's last known value. Averaged over the task's elements.
Actual start is the first scan date with some completion, actual finish the first with all of it: the scans
show work was under way, or done, by that date.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..model import COMPLETE_AT, Project, Task

SCHEDULE_UPDATE_COLUMNS = [
    "task_id",
    "name",
    "actual_start",
    "actual_finish",
    "percent_complete",
    "as_of",
    "planned_start",
    "planned_finish",
    "elements",
]


def _element_pocs(poc: pd.DataFrame) -> pd.DataFrame:
    """element x scan date of the final POC in 0..1, unknown cells carrying the last known value."""
    wide = poc.pivot_table(index="scan_date", columns="element", values="poc", aggfunc="first", dropna=False)
    wide = wide.sort_index().ffill()
    return (wide.where(wide < COMPLETE_AT, 100.0) / 100.0).clip(0.0, 1.0)


def task_completion(poc: pd.DataFrame, tasks: tuple[Task, ...]) -> pd.DataFrame:
    """scan date x task id: the task's completion 0..1 (NaN where none of its elements has a known POC yet)."""
    element = _element_pocs(poc)
    per_element: dict[str, list[tuple[Task, float, float]]] = {}
    for e in {e for t in tasks for e in t.elements}:
        own = sorted((t for t in tasks if e in t.elements), key=lambda t: (t.start, t.finish, t.task_id))
        total = float(sum(t.days for t in own))
        done = 0.0
        per_element[e] = []
        for t in own:
            per_element[e].append((t, done, t.days / total))
            done += t.days / total
    out = {}
    for t in tasks:
        parts = []
        for e in t.elements:
            if e not in element.columns:
                continue
            before, share = next((b, s) for task, b, s in per_element[e] if task is t)
            parts.append(((element[e] - before) / share).clip(0.0, 1.0))
        out[t.task_id] = pd.concat(parts, axis=1).mean(axis=1) if parts else pd.Series(np.nan, index=element.index)
    return pd.DataFrame(out, index=element.index)


def schedule_update(poc: pd.DataFrame, project: Project) -> pd.DataFrame:
    """One row per task: actual start and finish (scan dates), percent complete as of the last scan date."""
    tasks = project.tasks
    if not tasks or poc.empty:
        return pd.DataFrame({c: pd.Series([], dtype=object) for c in SCHEDULE_UPDATE_COLUMNS})
    done = task_completion(poc, tasks)
    last = done.index.max()
    rows = []
    for t in tasks:
        series = done[t.task_id]
        started = series.index[series > 0]
        finished = series.index[series >= 1.0 - 1e-9]
        value = series.loc[last]
        rows.append(
            {
                "task_id": t.task_id,
                "name": t.name,
                "actual_start": started[0] if len(started) else "",
                "actual_finish": finished[0] if len(finished) else "",
                "percent_complete": "" if pd.isna(value) else round(100.0 * float(value), 1),
                "as_of": last,
                "planned_start": t.start.isoformat(),
                "planned_finish": t.finish.isoformat(),
                "elements": ";".join(t.elements),
            }
        )
    return pd.DataFrame(rows, columns=SCHEDULE_UPDATE_COLUMNS)
