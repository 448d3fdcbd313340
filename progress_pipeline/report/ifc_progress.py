"""``progress.ifc``: the project's IFC design model with the measured progress written in.

Per element a property set ``PP_Progress`` (the project's prefix: ``Pset_`` is reserved for buildingSMART's
own sets): ``POC <date>`` for every scan date with a value (percent, after the rules), and for the latest scan
date ``ScanDate``, ``POC``, ``PlannedPOC``, ``Difference``, ``Status``, ``Confidence`` and ``Detected``. Per
task of the model's work schedule its IfcTaskTime ``ActualStart``, ``ActualFinish`` and ``Completion`` (a ratio,
0..1), from the measured POC of its outputs (report.schedule_update). Nothing else of the model changes.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import pandas as pd

from ..errors import InputError
from ..io._atomic import atomic_output
from ..model import Project
from .schedule_update import task_completion
from .status import element_status

PSET = "PP_Progress"


def _number(value) -> float | None:
    return None if pd.isna(value) else round(float(value), 2)


def element_properties(poc: pd.DataFrame) -> dict[str, dict]:
    """element -> the PP_Progress properties (values None where unknown are left out)."""
    poc = poc.assign(status=element_status(poc)).sort_values(["element", "scan_date"])
    out = {}
    for element, rows in poc.groupby("element", sort=False):
        props: dict = {}
        for _, r in rows.iterrows():
            if pd.notna(r["poc"]):
                props[f"POC {r['scan_date']}"] = _number(r["poc"])
        latest = rows.iloc[-1]
        props.update(
            {
                "ScanDate": str(latest["scan_date"]),
                "POC": _number(latest["poc"]),
                "PlannedPOC": _number(latest.get("planned_poc")),
                "Difference": _number(latest.get("difference")),
                "Status": str(latest["status"]),
                "Confidence": _number(latest["confidence"]) if "confidence" in rows.columns else None,
                "Detected": bool(latest["detected"]),
            }
        )
        out[str(element)] = {k: v for k, v in props.items() if v is not None}
    return out


def write_progress_ifc(poc: pd.DataFrame, project: Project, path: Path) -> Path:
    """Write the design model plus progress to ``path`` (atomically). The project's design must be an IFC."""
    import ifcopenshell
    import ifcopenshell.api.pset

    source = project.design_source
    if source is None or source.kind != "ifc":
        raise InputError(path, "progress.ifc needs an IFC design model (design/<anything>.ifc)")
    model = ifcopenshell.open(str(source.path))
    by_global_id = {e.global_id: e.name for e in project.elements if e.global_id}
    properties = element_properties(poc)
    with _owner_history(model):
        for global_id, name in by_global_id.items():
            if name not in properties:
                continue
            product = model.by_guid(global_id)
            pset = ifcopenshell.api.pset.add_pset(model, product=product, name=PSET)
            ifcopenshell.api.pset.edit_pset(model, pset=pset, properties=properties[name])
    _write_task_times(model, poc, project)
    path = Path(path)
    with atomic_output(path) as out:
        out.write(model.to_string().encode("utf-8"))
    return path


@contextlib.contextmanager
def _owner_history(model):
    """IFC2X3 requires an owner history on every new rooted entity: the API asks its settings for a user and
    an application; answer with this writer (restored afterwards: the settings are module globals)."""
    import ifcopenshell.api.owner.settings as owner

    if model.schema != "IFC2X3":
        yield
        return
    person = model.createIfcPerson(None, "progress_pipeline", None, None, None, None, None, None)
    organization = model.createIfcOrganization(None, "progress_pipeline", None, None, None)
    user = model.createIfcPersonAndOrganization(person, organization, None)
    application = model.createIfcApplication(organization, "0", "progress_pipeline", "progress_pipeline")
    saved = owner.get_user, owner.get_application
    owner.get_user, owner.get_application = (lambda f: user), (lambda f: application)
    try:
        yield
    finally:
        owner.get_user, owner.get_application = saved


def _write_task_times(model, poc: pd.DataFrame, project: Project) -> None:
    tasks = tuple(t for t in project.tasks if t.global_id)
    if not tasks or poc.empty or model.schema == "IFC2X3":
        return
    done = task_completion(poc, tasks)
    for t in tasks:
        try:
            entity = model.by_guid(t.global_id)
        except RuntimeError:
            continue  # a task of another schedule file, not of this model
        series = done[t.task_id]
        if series.isna().all():
            continue
        time = entity.TaskTime
        if time is None:
            time = model.createIfcTaskTime(Name=None, DataOrigin="MEASURED")
            entity.TaskTime = time
        started = series.index[series > 0]
        finished = series.index[series >= 1.0 - 1e-9]
        if len(started):
            time.ActualStart = f"{started[0]}T00:00:00"
        if len(finished):
            time.ActualFinish = f"{finished[0]}T00:00:00"
        completion = float(round(series.dropna().iloc[-1], 4))
        if completion > 0:  # IfcPositiveRatioMeasure: a task not started has no completion to state
            time.Completion = completion
