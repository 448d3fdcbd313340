"""Task schedules as owners hold them: an IFC model's work schedule, a Primavera P6 export (schedule.xer) or an
MS Project XML file (schedule.xml, MSPDI), turned into the plan and the precedence the method uses.

Planned POC of an element on a date (documented in README): each task producing it has a window from its
planned start day to its planned finish day (whole days, the finish day counts as worked); its elapsed share on
day d is (d - start + 1) / days, clipped to 0..1 (0 before the start, 1 from the finish on). An element produced
by several tasks takes their average weighted by the tasks' days, i.e. the share of its scheduled task-days
elapsed (a 2-day formwork task weighs less than a 10-day pour). The curve is piecewise linear with its corners on
the tasks' start-1 and finish days, so it is written out as schedule rows on those days, and the linear
interpolation of method.planning reproduces it exactly on every day.

Precedence between elements (rule b: a successor past 80 % makes its predecessors 100 %) holds when the
predecessor is finished by the time the successor is. A task link A -> B gives it when, by itself, the link
makes A finish no later than B: FS with lag L (B starts >= L after A finishes) when L + days(B) >= 0; FF when
L >= 0; SS when L + days(B) - days(A) >= 0; SF when L - days(A) >= 0. Each output of A then precedes each
output of B, unless the plan has it finish after that output (staged work). Links that do not qualify are
counted in one warning line.
"""

from __future__ import annotations

import datetime as dt
import re
import xml.etree.ElementTree as ET
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from ..model import Task
from .tables import _csv_rows, _find_cycle

LINK_TYPES = ("FS", "SS", "FF", "SF")
PLANNED_DECIMALS = 6  # planned POC rounded to 1e-6 %: task-day shares such as 3/10 read exactly 30


@dataclass(frozen=True)
class Link:
    """A precedence link between two tasks (ids as in Task.task_id); the lag in days."""

    predecessor: str
    successor: str
    kind: str  # FS | SS | FF | SF
    lag_days: float = 0.0


@dataclass(frozen=True)
class TaskSchedule:
    """Tasks that have dates and produce design elements, their links, and what could not be used."""

    source: Path
    kind: str  # ifc | xer | mspdi
    tasks: tuple[Task, ...]
    links: tuple[Link, ...]
    warnings: tuple[str, ...] = ()


def _listing(items: Sequence[str], limit: int = 5) -> str:
    shown = ", ".join(items[:limit])
    return shown + (f", ... (+{len(items) - limit} more)" if len(items) > limit else "")


# ------------------------------------------------------------------------------------------------ the plan


def planned_schedule(tasks: Sequence[Task], first_day: dt.date | None = None) -> pd.DataFrame:
    """The schedule table (element, date, planned_poc) of the tasks' elements, on every corner of their curves,
    from one day before the earliest start (or ``first_day``, when earlier) so every element reads 0 before its
    own tasks start."""
    by_element: dict[str, list[Task]] = defaultdict(list)
    for task in tasks:
        for element in task.elements:
            by_element[element].append(task)
    rows: list[tuple[str, dt.date, float]] = []
    if tasks:
        lead = min(t.start for t in tasks) - dt.timedelta(days=1)
        lead = min(lead, first_day) if first_day else lead
        for element in sorted(by_element):
            own = by_element[element]
            start = np.array([(t.start - dt.timedelta(days=1)).toordinal() for t in own], dtype=float)
            days = np.array([t.days for t in own], dtype=float)
            corners = np.unique(np.concatenate([[lead.toordinal()], start, start + days]))
            share = np.clip((corners[:, None] - start[None, :]) / days[None, :], 0.0, 1.0)
            planned = np.round(100.0 * (share * days).sum(axis=1) / days.sum(), PLANNED_DECIMALS)
            rows += [(element, dt.date.fromordinal(int(c)), float(p)) for c, p in zip(corners, planned)]
    return pd.DataFrame(
        {
            "element": pd.Series([r[0] for r in rows], dtype=object),
            "date": pd.Series([r[1] for r in rows], dtype=object),
            "planned_poc": pd.Series([r[2] for r in rows], dtype=np.float64),
        }
    )


def finishes_before(link: Link, pred: Task, succ: Task) -> bool:
    """Does the link by itself make ``pred`` finish no later than ``succ``? (module docstring)"""
    offset = link.lag_days
    if link.kind[1] == "S":
        offset += succ.days
    if link.kind[0] == "S":
        offset -= pred.days
    return offset >= 0


def element_precedence(schedule: TaskSchedule) -> tuple[tuple[tuple[str, str], ...], list[str]]:
    """(predecessor, successor) element pairs from the task links, in link order, and a warning line for the
    links that do not say the predecessor is finished first. A cycle is an InputError naming the schedule."""
    tasks = {t.task_id: t for t in schedule.tasks}
    finish: dict[str, dt.date] = {}
    for t in schedule.tasks:
        for e in t.elements:
            finish[e] = max(finish.get(e, t.finish), t.finish)
    pairs: list[tuple[str, str]] = []
    seen: set[tuple[str, str]] = set()
    loose: list[str] = []
    for link in schedule.links:
        pred, succ = tasks.get(link.predecessor), tasks.get(link.successor)
        if pred is None or succ is None:
            continue  # a link to a task that produces no element (summary, procurement...) says nothing here
        if not finishes_before(link, pred, succ):
            loose.append(f"{link.predecessor}->{link.successor} {link.kind} {link.lag_days:+g} d")
            continue
        for a in pred.elements:
            for b in succ.elements:
                if a != b and finish[a] <= finish[b] and (a, b) not in seen:
                    seen.add((a, b))
                    pairs.append((a, b))
    warnings = []
    if loose:
        warnings.append(
            f"{schedule.source}: {len(loose)} task link(s) do not make the predecessor finish before the successor"
            f" and give no element precedence: {_listing(loose)}"
        )
    cycle = _find_cycle(pairs)
    if cycle:
        raise InputError(
            schedule.source,
            "its task links make an element precedence cycle: " + " -> ".join(cycle) + " (give precedence.csv)",
        )
    return tuple(pairs), warnings


def _finish_schedule(
    source: Path, kind: str, tasks: list[Task], links: list[Link], warnings: list[str], undated: list[str]
) -> TaskSchedule:
    if undated:
        warnings.append(f"{source}: {len(undated)} task(s) without planned dates left out: {_listing(undated)}")
    for t in tasks:
        if t.finish < t.start:
            raise InputError(source, f"task '{t.task_id}' finishes ({t.finish}) before it starts ({t.start})")
    if not tasks:
        raise InputError(source, "no task with planned dates produces a design element")
    return TaskSchedule(source, kind, tuple(tasks), tuple(links), tuple(warnings))


# -------------------------------------------------------------------------------------------------- IFC


_DURATION_RE = re.compile(
    r"^P(?:(?P<Y>[\d.]+)Y)?(?:(?P<M>[\d.]+)M)?(?:(?P<W>[\d.]+)W)?(?:(?P<D>[\d.]+)D)?"
    r"(?:T(?:(?P<h>[\d.]+)H)?(?:(?P<m>[\d.]+)M)?(?:(?P<s>[\d.]+)S)?)?$"
)


def duration_days(text: str, work_hours_per_day: float = 24.0) -> float | None:
    """An ISO 8601 duration (IfcDuration) in days; hours count ``work_hours_per_day`` to the day (8 for work
    time). None when it does not parse."""
    text = str(text).strip()
    negative = text.startswith("-")
    m = _DURATION_RE.match(text.lstrip("-"))
    if not m or text.lstrip("-") in ("P", "PT"):
        return None
    v = {k: float(x) if x else 0.0 for k, x in m.groupdict().items()}
    days = v["Y"] * 365 + v["M"] * 30 + v["W"] * 7 + v["D"]
    days += (v["h"] + v["m"] / 60 + v["s"] / 3600) / work_hours_per_day
    return -days if negative else days


def _day(text) -> dt.date | None:
    if not text:
        return None
    try:
        return dt.date.fromisoformat(str(text)[:10])
    except ValueError:
        return None


def read_ifc_schedule(model, path: Path, element_of: dict[int, str]) -> TaskSchedule | None:
    """The model's tasks (IfcTask with IfcTaskTime; IFC4 and later) that produce design elements
    (IfcRelAssignsToProduct), and their IfcRelSequence links. None when the model has no task."""
    path = Path(path)
    all_tasks = list(model.by_type("IfcTask"))
    if not all_tasks:
        return None
    if model.schema == "IFC2X3":
        raise InputError(
            path,
            "IFC2X3 work schedules (IfcScheduleTimeControl) are not read; give schedule.csv, schedule.xer or schedule.xml",
        )
    warnings: list[str] = []
    tasks: list[Task] = []
    ids: dict[int, str] = {}
    undated, not_elements = [], []
    for task in all_tasks:
        products = [
            rel.RelatingProduct
            for rel in task.HasAssignments or ()
            if rel.is_a("IfcRelAssignsToProduct") and rel.RelatingProduct is not None
        ]
        elements = sorted({e for p in products for e in _elements_of(p, element_of)})
        label = task.Name or task.Identification or task.GlobalId
        if not elements:
            if products:
                not_elements.append(label)
            continue  # summary tasks and tasks producing nothing measurable
        time = task.TaskTime
        start = _day(time and (time.ScheduleStart or time.EarlyStart))
        finish = _day(time and (time.ScheduleFinish or time.EarlyFinish))
        if start is None or finish is None:
            undated.append(label)
            continue
        task_id = task.Identification or task.GlobalId
        ids[task.id()] = task_id
        tasks.append(Task(task_id, task.Name or task_id, start, finish, tuple(elements), task.GlobalId))
    if not_elements:
        warnings.append(
            f"{path}: {len(not_elements)} task(s) produce no design element (spatial structure or products "
            f"without a body) and are left out: {_listing(not_elements)}"
        )
    links: list[Link] = []
    odd: list[str] = []
    for rel in model.by_type("IfcRelSequence"):
        a, b = ids.get(rel.RelatingProcess.id()), ids.get(rel.RelatedProcess.id())
        if a is None or b is None:
            continue
        kind = {"FINISH_START": "FS", "START_START": "SS", "FINISH_FINISH": "FF", "START_FINISH": "SF"}.get(
            rel.SequenceType or "NOTDEFINED", "FS" if rel.SequenceType in (None, "NOTDEFINED") else None
        )
        if kind is None:
            odd.append(f"{a}->{b} {rel.SequenceType}")
            continue
        links.append(Link(a, b, kind, _lag_days(rel.TimeLag, tasks, a)))
    if odd:
        warnings.append(f"{path}: {len(odd)} user-defined sequence(s) left out: {_listing(odd)}")
    return _finish_schedule(path, "ifc", tasks, links, warnings, undated)


def _elements_of(product, element_of: dict[int, str]) -> list[str]:
    """A product's design elements: itself, or the parts of an assembly measured through its parts."""
    if product.id() in element_of:
        return [element_of[product.id()]]
    out = []
    for rel in getattr(product, "IsDecomposedBy", ()) or ():
        for part in rel.RelatedObjects:
            out += _elements_of(part, element_of)
    return out


def _lag_days(lag, tasks: list[Task], predecessor: str) -> float:
    """IfcLagTime -> days: an IfcDuration (work time: 8 h to the day) or a ratio of the predecessor's days."""
    if lag is None or lag.LagValue is None:
        return 0.0
    value = lag.LagValue
    if value.is_a("IfcRatioMeasure") or value.is_a("IfcPositiveRatioMeasure"):
        days = next((t.days for t in tasks if t.task_id == predecessor), 0)
        return float(value.wrappedValue) * days
    parsed = duration_days(value.wrappedValue, 8.0 if lag.DurationType == "WORKTIME" else 24.0)
    return parsed or 0.0


# ----------------------------------------------------------------------------------- tasks -> elements


@dataclass(frozen=True)
class ElementLookup:
    """Element names and GlobalIds of the design, for tying schedule tasks to elements."""

    names: frozenset[str]
    by_global_id: dict[str, str]

    def find(self, text: str) -> str | None:
        text = str(text).strip()
        if text in self.names:
            return text
        return self.by_global_id.get(text)


def read_task_elements(path: Path, lookup: ElementLookup) -> dict[str, list[str]]:
    """task_elements.csv (task_id,element; element a name or a GlobalId) -> task id -> elements, file order."""
    path = Path(path)
    out: dict[str, list[str]] = defaultdict(list)
    for line, (task_id, element) in _csv_rows(path, ("task_id", "element")):
        name = lookup.find(element)
        if name is None:
            raise InputError(
                path, f"line {line}: unknown element '{element}' (no design element of that name or GlobalId)"
            )
        if not task_id:
            raise InputError(path, f"line {line}: empty task_id")
        if name not in out[task_id]:
            out[task_id].append(name)
    return dict(out)


def _tie(
    source: Path,
    raw: Iterable[tuple[str, str, dt.date | None, dt.date | None, str | None]],
    task_elements: dict[str, list[str]] | None,
    task_elements_path: Path | None,
    lookup: ElementLookup,
    field: str,
) -> tuple[list[Task], list[str], list[str]]:
    """(task id, name, start, finish, field value) rows -> Tasks with their elements; the undated tied tasks and
    the warning lines (field values that name no element)."""
    tasks, undated, unknown = [], [], []
    known_ids = set()
    for task_id, name, start, finish, value in raw:
        known_ids.add(task_id)
        if task_elements is not None:
            elements = task_elements.get(task_id, [])
        elif value:
            found = lookup.find(value)
            elements = [found] if found else []
            if not found:
                unknown.append(f"{task_id}={value}")
        else:
            elements = []
        if not elements:
            continue
        if start is None or finish is None:
            undated.append(task_id)
            continue
        tasks.append(Task(task_id, name or task_id, start, finish, tuple(elements)))
    if task_elements is not None:
        missing = [t for t in task_elements if t not in known_ids]
        if missing:
            raise InputError(task_elements_path, f"task(s) not in {source.name}: {_listing(missing)}")
    warnings = []
    if unknown:
        warnings.append(
            f"{source}: {len(unknown)} task(s) whose {field} names no design element left out: {_listing(unknown)}"
        )
    return tasks, undated, warnings


def _untied(source: Path) -> InputError:
    return InputError(
        source,
        "its tasks are not tied to design elements: add task_elements.csv (task_id,element) or name the activity"
        ' code / custom field holding the element in project.toml ([schedule] element_field = "...")',
    )


# ------------------------------------------------------------------------------------------ Primavera P6


def read_xer(
    path: Path,
    lookup: ElementLookup,
    task_elements: dict[str, list[str]] | None = None,
    element_field: str = "",
    task_elements_path: Path | None = None,
) -> TaskSchedule:
    """schedule.xer (P6 export, read with xerparser): tasks by Activity ID with their planned start/finish
    (target dates), tied to elements by task_elements.csv or the activity code / user-defined field
    ``element_field``; relationships (TASKPRED) with their lags (hours, at the calendar's hours per day)."""
    from xerparser import Xer

    path = Path(path)
    if task_elements is None and not element_field:
        raise _untied(path)
    try:
        xer = Xer.reader(path)
    except Exception as err:  # xerparser raises ValueError, KeyError, CorruptXerFile... on bad files
        raise InputError(
            path, f"cannot read the P6 export: {' '.join(str(err).split()) or type(err).__name__}"
        ) from None

    def value_of(task) -> str | None:
        for code_type, code in task.activity_codes.items():
            if code_type.name == element_field:
                return code.code if lookup.find(code.code) else code.name
        for udf, value in task.user_defined_fields.items():
            if udf.label == element_field:
                return str(value)
        return None

    if task_elements is None:
        has_field = any(t.name == element_field for t in xer.activity_code_types.values()) or any(
            u.label == element_field for u in xer.udf_types.values()
        )
        if not has_field:
            raise InputError(path, f"no activity code or user-defined field named '{element_field}' (project.toml)")
    raw = [
        (t.task_code, t.name, _as_day(t.target_start_date), _as_day(t.target_end_date), value_of(t))
        for t in xer.tasks.values()
    ]
    tasks, undated, warnings = _tie(path, raw, task_elements, task_elements_path, lookup, element_field)
    links = []
    for rel in xer.relationships.values():
        hours_per_day = getattr(rel.successor.calendar, "day_hr_cnt", None) or 8.0
        links.append(
            Link(rel.predecessor.task_code, rel.successor.task_code, rel.link, float(rel.lag_hr_cnt) / hours_per_day)
        )
    return _finish_schedule(path, "xer", tasks, links, warnings, undated)


def _as_day(value) -> dt.date | None:
    if value is None:
        return None
    return value.date() if isinstance(value, dt.datetime) else value


# ------------------------------------------------------------------------------------ MS Project (MSPDI)

_MSP_LINK_TYPES = {"0": "FF", "1": "FS", "2": "SF", "3": "SS"}
_MSP_ELAPSED_FORMATS = {"4", "6", "8", "10", "12"}  # em, eh, ed, ew, emo: elapsed time
_MSP_PERCENT_FORMATS = {"19", "20"}


def read_mspdi(
    path: Path,
    lookup: ElementLookup,
    task_elements: dict[str, list[str]] | None = None,
    element_field: str = "",
    task_elements_path: Path | None = None,
) -> TaskSchedule:
    """schedule.xml (MS Project XML, MSPDI; the standard library's XML parser): tasks by UID with Start/Finish,
    tied to elements by task_elements.csv or the custom field ``element_field`` (its alias or field name, e.g.
    Text1); PredecessorLink with Type and LinkLag (tenths of minutes, at the project's minutes per day)."""
    path = Path(path)
    if task_elements is None and not element_field:
        raise _untied(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as err:
        raise InputError(path, f"cannot read the MS Project XML: {' '.join(str(err).split())}") from None
    ns = root.tag[: root.tag.index("}") + 1] if root.tag.startswith("{") else ""
    if root.tag != f"{ns}Project":
        raise InputError(path, f"not an MS Project XML file (root element {root.tag!r}, expected Project)")

    def text(node, tag, default=""):
        child = node.find(f"{ns}{tag}")
        return child.text.strip() if child is not None and child.text else default

    minutes_per_day = float(text(root, "MinutesPerDay", "480") or 480)
    field_id = None
    if task_elements is None:
        for attr in root.iterfind(f"{ns}ExtendedAttributes/{ns}ExtendedAttribute"):
            if element_field in (text(attr, "Alias"), text(attr, "FieldName")):
                field_id = text(attr, "FieldID")
        if field_id is None:
            raise InputError(path, f"no custom field named '{element_field}' (alias or field name; project.toml)")
    raw, links, odd = [], [], []
    for node in root.iterfind(f"{ns}Tasks/{ns}Task"):
        uid = text(node, "UID")
        if not uid or uid == "0" or text(node, "IsNull") == "1":
            continue  # UID 0 is the project summary task
        value = None
        for attr in node.iterfind(f"{ns}ExtendedAttribute"):
            if text(attr, "FieldID") == field_id:
                value = text(attr, "Value")
        start, finish = _day(text(node, "Start")), _day(text(node, "Finish"))
        raw.append((uid, text(node, "Name"), start, finish, value))
        for link in node.iterfind(f"{ns}PredecessorLink"):
            pred = text(link, "PredecessorUID")
            kind = _MSP_LINK_TYPES.get(text(link, "Type", "1"), "FS")
            lag, fmt = float(text(link, "LinkLag", "0") or 0) / 10.0, text(link, "LagFormat", "7")
            if fmt in _MSP_PERCENT_FORMATS:
                odd.append(f"{pred}->{uid}")
                lag_days = 0.0
            else:
                lag_days = lag / (24 * 60 if fmt in _MSP_ELAPSED_FORMATS else minutes_per_day)
            links.append(Link(pred, uid, kind, lag_days))
    tasks, undated, warnings = _tie(path, raw, task_elements, task_elements_path, lookup, element_field)
    if odd:
        warnings.append(f"{path}: {len(odd)} percentage lag(s) read as 0: {_listing(odd)}")
    return _finish_schedule(path, "mspdi", tasks, links, warnings, undated)
