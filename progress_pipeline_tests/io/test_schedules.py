"""Task schedules: the IFC work schedule of buildingSMART's scheduling sample, P6 (XER) and MS Project (MSPDI)
samples written here as those tools export them, the planned-POC curve and the link rule."""

from __future__ import annotations

import datetime as dt
import shutil
from pathlib import Path

import numpy as np
import pytest

from progress_pipeline.errors import ConfigError, InputError
from progress_pipeline.io.project import load_project
from progress_pipeline.io.schedules import (
    ElementLookup,
    Link,
    TaskSchedule,
    duration_days,
    element_precedence,
    finishes_before,
    planned_schedule,
    read_mspdi,
    read_xer,
)
from progress_pipeline.method.planning import planned_poc
from progress_pipeline.model import Task
from progress_pipeline_tests.builders import make_project
from progress_pipeline_tests.conftest import IFC_FIXTURES

D = dt.date.fromisoformat
SCHEDULING = next((p for p in IFC_FIXTURES if p.name == "construction-scheduling-task.ifc"), None)
needs_scheduling = pytest.mark.skipif(
    SCHEDULING is None, reason="../shared/fixtures/ifc not found (buildingSMART samples)"
)


# ------------------------------------------------------------------------------------ the planned curve


def test_planned_poc_is_the_share_of_task_days_elapsed_on_every_day():
    # Deck: a 3-day task, then a 7-day task after a gap; planning's interpolation of the rows must give the
    # task-day share exactly on every day, 0 before, 100 after.
    tasks = [
        Task("D1", "deck stage 1", D("2018-06-04"), D("2018-06-06"), ("Deck",)),
        Task("D2", "deck stage 2", D("2018-06-11"), D("2018-06-17"), ("Deck",)),
        Task("P1", "parapet", D("2018-06-20"), D("2018-06-20"), ("Parapet",)),  # a one-day task
    ]
    schedule = planned_schedule(tasks)
    assert planned_poc(schedule, "Deck", D("2018-06-02")) is None  # before the day before the first start
    for k in range(-1, 25):
        day = D("2018-06-04") + dt.timedelta(days=k)
        done = min(max((day - D("2018-06-03")).days, 0), 3) + min(max((day - D("2018-06-10")).days, 0), 7)
        assert planned_poc(schedule, "Deck", day) == pytest.approx(100 * done / 10, abs=1e-9), day
        assert planned_poc(schedule, "Parapet", day) == (100.0 if day >= D("2018-06-20") else 0.0)
    assert planned_poc(schedule, "Deck", D("2018-06-06")) == 30.0  # exactly, not 30.000000000000004


def test_planned_rows_start_before_the_first_scan_when_it_is_earlier():
    tasks = [Task("A", "a", D("2018-06-04"), D("2018-06-05"), ("Deck",))]
    schedule = planned_schedule(tasks, first_day=D("2018-05-01"))
    assert planned_poc(schedule, "Deck", D("2018-05-01")) == 0.0
    assert planned_poc(schedule, "Deck", D("2018-04-30")) is None  # before anything is known


@pytest.mark.parametrize(
    "kind, lag, pred_days, succ_days, expected",
    [
        ("FS", 0, 5, 5, True),
        ("FS", -4, 5, 5, True),  # a lead shorter than the successor: the predecessor still finishes first
        ("FS", -6, 5, 5, False),
        ("FF", 0, 5, 5, True),
        ("FF", -1, 5, 5, False),
        ("SS", 0, 5, 10, True),  # a short predecessor started first finishes before a long successor
        ("SS", 0, 10, 5, False),
        ("SS", 6, 10, 5, True),
        ("SF", 4, 5, 5, False),
        ("SF", 5, 5, 5, True),
    ],
)
def test_a_link_gives_precedence_when_it_makes_the_predecessor_finish_first(kind, lag, pred_days, succ_days, expected):
    pred = Task("A", "a", D("2018-06-01"), D("2018-06-01") + dt.timedelta(days=pred_days - 1), ("x",))
    succ = Task("B", "b", D("2018-07-01"), D("2018-07-01") + dt.timedelta(days=succ_days - 1), ("y",))
    assert finishes_before(Link("A", "B", kind, lag), pred, succ) is expected


def test_staged_work_and_cycles():
    # A -> B on the first stages, but the plan has A finish after B: no precedence (staged construction).
    tasks = (
        Task("A1", "a1", D("2018-06-01"), D("2018-06-02"), ("A",)),
        Task("B1", "b1", D("2018-06-04"), D("2018-06-05"), ("B",)),
        Task("A2", "a2", D("2018-06-20"), D("2018-06-22"), ("A",)),
    )
    pairs, _ = element_precedence(TaskSchedule(Path("s.xer"), "xer", tasks, (Link("A1", "B1", "FS"),)))
    assert pairs == ()
    cyclic = (
        Task("A", "a", D("2018-06-01"), D("2018-06-05"), ("A", "B")),
        Task("B", "b", D("2018-06-01"), D("2018-06-05"), ("B", "A")),
    )
    with pytest.raises(InputError, match=r"s\.xer: .*precedence cycle: A -> B -> A"):
        element_precedence(TaskSchedule(Path("s.xer"), "xer", cyclic, (Link("A", "B", "FF"),)))


def test_iso_durations():
    assert duration_days("P2D") == 2
    assert duration_days("PT16H", 8.0) == 2
    assert duration_days("P0Y0M1DT12H0M0S") == 1.5
    assert duration_days("-P1W") == -7
    assert duration_days("nonsense") is None


# ---------------------------------------------------------------------------- the IFC scheduling sample


@needs_scheduling
def test_buildingsmart_scheduling_sample_gives_its_plan_and_precedence(tmp_path):
    root = tmp_path / "p"
    (root / "design").mkdir(parents=True)
    shutil.copy(SCHEDULING, root / "design" / SCHEDULING.name)
    (root / "project.toml").write_text('name = "sched"\n[registration]\ncoarse = "none"\n')
    (root / "scans").mkdir()
    (root / "scans" / "2010-09-22.xyz").write_text("0 0 0\n1 0 0\n0 1 0\n")
    project = load_project(root)
    # The slab on 9/20, then the four walls one a day (each one day, 08:00-16:00; early times, as the sample
    # leaves the scheduled ones out on the leaf tasks).
    days = {"Slab #1": "2010-09-20", "Wall #1": "2010-09-21", "Wall #2": "2010-09-22", "Wall #3": "2010-09-23"}
    for element, day in days.items():
        before = D(day) - dt.timedelta(days=1)
        assert planned_poc(project.schedule, element, before) == 0.0
        assert planned_poc(project.schedule, element, day) == 100.0
    assert planned_poc(project.schedule, "Wall #4", "2010-09-21") == 0.0  # the day before the scan reads 0
    # FINISH_START slab -> each wall, then wall n -> wall n+1
    assert set(project.precedence) == {("Slab #1", f"Wall #{k}") for k in range(1, 5)} | {
        ("Wall #1", "Wall #2"),
        ("Wall #2", "Wall #3"),
        ("Wall #3", "Wall #4"),
    }
    assert [t.name for t in project.tasks] == ["Slab #1", "Wall #1", "Wall #2", "Wall #3", "Wall #4"]
    assert project.tasks[0].global_id == "3vesIabXX7guLU5lIRuXh7"
    # The root task produces the storey (spatial structure): listed, one line
    (line,) = project.warnings
    assert "Ground Level" in line and "no design element" in line and "\n" not in line
    assert project.design_source.schedule == "ifc"


@needs_scheduling
def test_schedule_csv_wins_over_the_ifc_work_schedule(tmp_path):
    root = tmp_path / "p"
    (root / "design").mkdir(parents=True)
    shutil.copy(SCHEDULING, root / "design" / "model.ifc")
    (root / "project.toml").write_text('name = "sched"\n[registration]\ncoarse = "none"\n')
    (root / "scans").mkdir()
    (root / "scans" / "2010-09-22.xyz").write_text("0 0 0\n1 0 0\n0 1 0\n")
    (root / "schedule.csv").write_text("element,date,planned_poc\nWall #1,2010-09-22,40\n")
    (root / "precedence.csv").write_text("predecessor,successor\nWall #2,Wall #1\n")
    project = load_project(root)
    assert project.schedule["planned_poc"].tolist() == [40.0]
    assert project.precedence == (("Wall #2", "Wall #1"),)
    assert project.tasks == ()


# ---------------------------------------------------------------------------------- P6 and MS Project


def _table(name: str, columns: list[str], rows: list[dict]) -> str:
    lines = [f"%T\t{name}", "%F\t" + "\t".join(columns)]
    lines += ["%R\t" + "\t".join(str(r.get(c, "")) for c in columns) for r in rows]
    return "\n".join(lines)


_TASK_COLUMNS = [
    "task_id",
    "proj_id",
    "wbs_id",
    "clndr_id",
    "phys_complete_pct",
    "rev_fdbk_flag",
    "est_wt",
    "lock_plan_flag",
    "auto_compute_act_flag",
    "complete_pct_type",
    "task_type",
    "duration_type",
    "status_code",
    "task_code",
    "task_name",
    "rsrc_id",
    "total_float_hr_cnt",
    "free_float_hr_cnt",
    "remain_drtn_hr_cnt",
    "act_work_qty",
    "remain_work_qty",
    "target_work_qty",
    "target_drtn_hr_cnt",
    "target_equip_qty",
    "act_equip_qty",
    "remain_equip_qty",
    "cstr_date",
    "act_start_date",
    "act_end_date",
    "late_start_date",
    "late_end_date",
    "expect_end_date",
    "early_start_date",
    "early_end_date",
    "restart_date",
    "reend_date",
    "target_start_date",
    "target_end_date",
    "rem_late_start_date",
    "rem_late_end_date",
    "cstr_type",
    "priority_type",
    "suspend_date",
    "resume_date",
    "float_path",
    "float_path_order",
    "guid",
    "tmpl_guid",
    "cstr_date2",
    "cstr_type2",
    "driving_path_flag",
    "act_this_per_work_qty",
    "act_this_per_equip_qty",
    "external_early_start_date",
    "external_late_end_date",
    "create_date",
    "update_date",
    "create_user",
    "update_user",
    "location_id",
]

# (task_id, Activity ID, name, planned start, planned finish, activity code "Element")
P6_TASKS = [
    ("1001", "A1010", "South abutment forms", "2018-06-11", "2018-06-15", "Abutment_S"),
    ("1002", "A1020", "South abutment pour", "2018-06-18", "2018-06-22", "Abutment_S"),
    ("1003", "A1030", "Deck stage 1", "2018-06-25", "2018-06-29", "Deck"),
    ("1004", "A1040", "Deck stage 2", "2018-07-09", "2018-07-13", "Deck"),
    ("1005", "A1050", "Parapet", "2018-07-16", "2018-07-20", "Parapet_W"),
    ("1006", "A1060", "Survey", "2018-06-04", "2018-06-05", ""),  # produces no element
]
# (pred task_id, succ task_id, type, lag hours)
P6_LINKS = [
    ("1002", "1003", "PR_FS", 16),  # 2 working days at 8 h
    ("1004", "1005", "PR_FS", 0),
    ("1001", "1005", "PR_SS", 0),  # forms (5 d) start before the parapet (5 d): finishes first, so precedence
    ("1002", "1005", "PR_SF", 0),  # SF ties the pour's start only: does not say it finishes first
    ("1006", "1001", "PR_FS", 0),  # from a task without elements: says nothing here
]


def write_xer(path: Path, with_codes: bool = True) -> Path:
    """A P6 export as P6 writes it (tab-separated tables, full column sets of the tables xerparser reads)."""
    stamp = "2018-06-01 00:00"
    parts = ["ERMHDR\t19.12\t2018-06-01\tProject\tadmin\tAdmin User\tdbxDatabaseNoName\tProject Management\tUSD"]
    parts.append(
        _table(
            "CALENDAR",
            [
                "clndr_id",
                "default_flag",
                "clndr_name",
                "proj_id",
                "base_clndr_id",
                "last_chng_date",
                "clndr_type",
                "day_hr_cnt",
                "week_hr_cnt",
                "month_hr_cnt",
                "year_hr_cnt",
                "rsrc_private",
                "clndr_data",
            ],
            [
                dict(
                    clndr_id=1,
                    default_flag="Y",
                    clndr_name="Standard 5 Day",
                    last_chng_date=stamp,
                    clndr_type="CA_Base",
                )
                | dict(day_hr_cnt=8, week_hr_cnt=40, month_hr_cnt=172, year_hr_cnt=2000, rsrc_private="N")
            ],
        )
    )
    parts.append(
        _table(
            "PROJECT",
            [
                "proj_id",
                "proj_short_name",
                "clndr_id",
                "last_recalc_date",
                "plan_start_date",
                "plan_end_date",
                "scd_end_date",
                "add_date",
                "export_flag",
                "last_fin_dates_id",
                "last_schedule_date",
            ],
            [
                dict(
                    proj_id=10,
                    proj_short_name="TINY",
                    clndr_id=1,
                    last_recalc_date=stamp,
                    plan_start_date="2018-06-04 08:00",
                )
                | dict(scd_end_date="2018-07-20 17:00", add_date=stamp, export_flag="Y")
            ],
        )
    )
    parts.append(
        _table(
            "SCHEDOPTIONS",
            [
                "schedoptions_id",
                "proj_id",
                "sched_outer_depend_type",
                "sched_open_critical_flag",
                "sched_lag_early_start_flag",
                "sched_retained_logic",
                "sched_setplantoforecast",
                "sched_float_type",
                "sched_use_expect_end_flag",
                "sched_progress_override",
            ],
            [
                dict(schedoptions_id=1, proj_id=10, sched_outer_depend_type="SD_Both", sched_open_critical_flag="N")
                | dict(sched_lag_early_start_flag="Y", sched_retained_logic="Y", sched_setplantoforecast="N")
                | dict(sched_float_type="FT_FF", sched_use_expect_end_flag="Y", sched_progress_override="N")
            ],
        )
    )
    parts.append(
        _table(
            "PROJWBS",
            [
                "wbs_id",
                "proj_id",
                "seq_num",
                "proj_node_flag",
                "status_code",
                "wbs_short_name",
                "wbs_name",
                "parent_wbs_id",
            ],
            [
                dict(
                    wbs_id=100,
                    proj_id=10,
                    seq_num=1,
                    proj_node_flag="Y",
                    status_code="WS_Open",
                    wbs_short_name="TINY",
                    wbs_name="Tiny bridge",
                )
            ],
        )
    )
    rows = []
    for uid, code, name, start, finish, _element in P6_TASKS:
        hours = 8 * ((D(finish) - D(start)).days + 1)
        rows.append(
            dict(task_id=uid, proj_id=10, wbs_id=100, clndr_id=1, phys_complete_pct=0, complete_pct_type="CP_Drtn")
            | dict(task_type="TT_Task", duration_type="DT_FixedDUR2", status_code="TK_NotStart", task_code=code)
            | dict(
                task_name=name, remain_drtn_hr_cnt=hours, target_drtn_hr_cnt=hours, float_path="", float_path_order=""
            )
            | dict(target_start_date=f"{start} 08:00", target_end_date=f"{finish} 17:00", driving_path_flag="N")
            | dict(
                early_start_date=f"{start} 08:00",
                early_end_date=f"{finish} 17:00",
                create_date=stamp,
                update_date=stamp,
            )
        )
    parts.append(_table("TASK", _TASK_COLUMNS, rows))
    parts.append(
        _table(
            "TASKPRED",
            [
                "task_pred_id",
                "task_id",
                "pred_task_id",
                "proj_id",
                "pred_proj_id",
                "pred_type",
                "lag_hr_cnt",
                "float_path",
                "aref",
                "arls",
            ],
            [
                dict(
                    task_pred_id=k,
                    task_id=succ,
                    pred_task_id=pred,
                    proj_id=10,
                    pred_proj_id=10,
                    pred_type=kind,
                    lag_hr_cnt=lag,
                )
                for k, (pred, succ, kind, lag) in enumerate(P6_LINKS)
            ],
        )
    )
    if with_codes:
        parts.append(
            _table(
                "ACTVTYPE",
                [
                    "actv_code_type_id",
                    "actv_short_len",
                    "seq_num",
                    "actv_code_type",
                    "proj_id",
                    "wbs_id",
                    "actv_code_type_scope",
                ],
                [
                    dict(
                        actv_code_type_id=7,
                        actv_short_len=20,
                        seq_num=1,
                        actv_code_type="Element",
                        proj_id=10,
                        actv_code_type_scope="AS_Project",
                    )
                ],
            )
        )
        elements = sorted({t[5] for t in P6_TASKS if t[5]})
        parts.append(
            _table(
                "ACTVCODE",
                ["actv_code_id", "parent_actv_code_id", "actv_code_type_id", "actv_code_name", "short_name", "seq_num"],
                [
                    dict(
                        actv_code_id=70 + k,
                        actv_code_type_id=7,
                        actv_code_name=f"{e} (design)",
                        short_name=e,
                        seq_num=k,
                    )
                    for k, e in enumerate(elements)
                ],
            )
        )
        parts.append(
            _table(
                "TASKACTV",
                ["task_id", "actv_code_type_id", "actv_code_id", "proj_id"],
                [
                    dict(task_id=t[0], actv_code_type_id=7, actv_code_id=70 + elements.index(t[5]), proj_id=10)
                    for t in P6_TASKS
                    if t[5]
                ],
            )
        )
    path.write_text("\n".join(parts) + "\n%E\n", encoding="cp1252")
    return path


def write_mspdi(path: Path) -> Path:
    """An MS Project XML (MSPDI) file: the same tasks by UID, the element in custom field Text1 (alias
    "Element"), predecessor links with LinkLag in tenths of minutes (480 minutes a day)."""
    ns = "http://schemas.microsoft.com/project"
    types = {"PR_FS": 1, "PR_SS": 3, "PR_FF": 0, "PR_SF": 2}
    tasks = []
    for uid, _code, name, start, finish, element in P6_TASKS:
        links = "".join(
            f"<PredecessorLink><PredecessorUID>{p}</PredecessorUID><Type>{types[k]}</Type><CrossProject>0</CrossProject>"
            f"<LinkLag>{lag * 60 * 10}</LinkLag><LagFormat>7</LagFormat></PredecessorLink>"
            for p, s, k, lag in P6_LINKS
            if s == uid
        )
        field = (
            f"<ExtendedAttribute><FieldID>188743731</FieldID><Value>{element}</Value></ExtendedAttribute>"
            if element
            else ""
        )
        tasks.append(
            f"<Task><UID>{uid}</UID><ID>{uid[-1]}</ID><Name>{name}</Name><Type>0</Type><IsNull>0</IsNull>"
            f"<Start>{start}T08:00:00</Start><Finish>{finish}T17:00:00</Finish><Duration>PT40H0M0S</Duration>"
            f"<Summary>0</Summary><Milestone>0</Milestone><PercentComplete>0</PercentComplete>{field}{links}</Task>"
        )
    path.write_text(
        f'<?xml version="1.0" encoding="UTF-8" standalone="yes"?>\n<Project xmlns="{ns}"><SaveVersion>14</SaveVersion>'
        "<Name>tiny.xml</Name><MinutesPerDay>480</MinutesPerDay><MinutesPerWeek>2400</MinutesPerWeek>"
        "<ExtendedAttributes><ExtendedAttribute><FieldID>188743731</FieldID><FieldName>Text1</FieldName>"
        "<Alias>Element</Alias></ExtendedAttribute></ExtendedAttributes>"
        "<Tasks><Task><UID>0</UID><ID>0</ID><Name>Tiny bridge</Name><Summary>1</Summary>"
        "<Start>2018-06-04T08:00:00</Start><Finish>2018-07-20T17:00:00</Finish></Task>"
        + "".join(tasks)
        + "</Tasks></Project>\n",
        encoding="utf-8",
    )
    return path


LOOKUP = ElementLookup(frozenset({"Abutment_S", "Abutment_N", "Deck", "Parapet_W"}), {"2O2Fr$t4X7Zf8NOew3FLOH": "Deck"})
EXPECTED_PAIRS = {("Abutment_S", "Deck"), ("Deck", "Parapet_W"), ("Abutment_S", "Parapet_W")}


def _check_plan_and_precedence(schedule: TaskSchedule, ids: dict[str, str]):
    plan = planned_schedule(schedule.tasks)
    assert planned_poc(plan, "Deck", "2018-07-01") == 50.0  # 5 of its 10 task-days
    assert planned_poc(plan, "Deck", "2018-07-11") == 80.0  # 5 + 3 of 10
    assert planned_poc(plan, "Abutment_S", "2018-06-15") == 50.0
    assert planned_poc(plan, "Parapet_W", "2018-07-15") == 0.0
    assert planned_poc(plan, "Parapet_W", "2018-07-20") == 100.0
    assert "Abutment_N" not in set(plan["element"])  # no task produces it
    fs = next(link for link in schedule.links if link.predecessor == ids["1002"] and link.successor == ids["1003"])
    assert fs.kind == "FS" and fs.lag_days == 2.0  # 16 working hours at 8 h a day
    pairs, warnings = element_precedence(schedule)
    assert set(pairs) == EXPECTED_PAIRS
    (line,) = warnings
    assert f"{ids['1002']}->{ids['1005']} SF" in line and "1 task link(s)" in line


def test_p6_xer_with_an_activity_code_gives_planned_poc_and_precedence(tmp_path):
    schedule = read_xer(write_xer(tmp_path / "schedule.xer"), LOOKUP, element_field="Element")
    assert [t.task_id for t in schedule.tasks] == ["A1010", "A1020", "A1030", "A1040", "A1050"]  # Activity IDs
    assert schedule.tasks[2].start == D("2018-06-25") and schedule.tasks[2].finish == D("2018-06-29")
    _check_plan_and_precedence(schedule, {t[0]: t[1] for t in P6_TASKS})


def test_p6_xer_tied_by_task_elements_csv_with_global_ids(tmp_path):
    xer = write_xer(tmp_path / "schedule.xer", with_codes=False)
    mapping = {
        "A1010": ["Abutment_S"],
        "A1020": ["Abutment_S"],
        "A1030": ["Deck"],
        "A1040": ["Deck"],
        "A1050": ["Parapet_W"],
    }
    schedule = read_xer(xer, LOOKUP, task_elements=mapping)
    _check_plan_and_precedence(schedule, {t[0]: t[1] for t in P6_TASKS})
    with pytest.raises(InputError, match="not tied to design elements") as err:
        read_xer(xer, LOOKUP)
    assert str(err.value).startswith(str(xer))
    with pytest.raises(InputError, match="no activity code or user-defined field named 'Element'"):
        read_xer(xer, LOOKUP, element_field="Element")


def test_ms_project_xml_with_a_custom_field_gives_planned_poc_and_precedence(tmp_path):
    schedule = read_mspdi(write_mspdi(tmp_path / "schedule.xml"), LOOKUP, element_field="Element")
    assert [t.task_id for t in schedule.tasks] == ["1001", "1002", "1003", "1004", "1005"]  # UIDs
    _check_plan_and_precedence(schedule, {t[0]: t[0] for t in P6_TASKS})
    by_field_name = read_mspdi(tmp_path / "schedule.xml", LOOKUP, element_field="Text1")
    assert by_field_name.tasks == schedule.tasks


def test_bad_schedule_files_fail_with_one_line(tmp_path):
    bad = tmp_path / "schedule.xer"
    bad.write_text("not an export\n")
    with pytest.raises(InputError, match="cannot read the P6 export") as err:
        read_xer(bad, LOOKUP, element_field="Element")
    assert "\n" not in str(err.value)
    xml = tmp_path / "schedule.xml"
    xml.write_text("<Project><Tasks>")
    with pytest.raises(InputError, match="cannot read the MS Project XML"):
        read_mspdi(xml, LOOKUP, element_field="Element")


def test_project_folder_with_a_p6_schedule_and_task_elements_csv(tmp_path):
    root = make_project(tmp_path / "tiny")
    (root / "schedule.csv").unlink()
    (root / "precedence.csv").unlink()
    write_xer(root / "schedule.xer", with_codes=False)
    (root / "task_elements.csv").write_text(
        "task_id,element\nA1010,Abutment_S\nA1020,Abutment_S\nA1030,Deck\nA1040,Deck\nA1050,Parapet_W\n"
    )
    project = load_project(root)
    assert (
        project.files["schedule"] == root / "schedule.xer"
        and project.files["task_elements"] == root / "task_elements.csv"
    )
    assert set(project.precedence) == EXPECTED_PAIRS
    assert planned_poc(project.schedule, "Deck", "2018-07-01") == 50.0
    assert any("Abutment_N" in w and "no planned POC" in w for w in project.warnings)
    (root / "task_elements.csv").write_text("task_id,element\nA1010,Pier_9\n")
    with pytest.raises(InputError, match=r"task_elements\.csv: line 2: unknown element 'Pier_9'"):
        load_project(root)
    (root / "task_elements.csv").write_text("task_id,element\nA9999,Deck\n")
    with pytest.raises(InputError, match=r"task_elements\.csv: task\(s\) not in schedule\.xer: A9999"):
        load_project(root)
    (root / "task_elements.csv").unlink()
    (root / "project.toml").write_text((root / "project.toml").read_text() + '[schedule]\nelement_field = "Element"\n')
    with pytest.raises(InputError, match="no activity code or user-defined field named 'Element'"):
        load_project(root)
    write_mspdi(root / "schedule.xml")
    with pytest.raises(InputError, match="both schedule.xer and schedule.xml"):
        load_project(root)
    (root / "schedule.xer").unlink()
    assert set(load_project(root).precedence) == EXPECTED_PAIRS


def test_schedule_table_of_project_toml_is_validated(tmp_path):
    root = make_project(tmp_path / "tiny")
    (root / "project.toml").write_text((root / "project.toml").read_text() + "[schedule]\nelement_column = 3\n")
    with pytest.raises(ConfigError, match="unknown key 'schedule.element_column'"):
        load_project(root)
    (root / "project.toml").write_text(
        (root / "project.toml").read_text().replace("element_column = 3", 'element_field = " Element"')
    )
    with pytest.raises(ConfigError, match="schedule.element_field must be a name without leading or trailing spaces"):
        load_project(root)


def test_no_plan_at_all_names_every_source(tmp_path):
    root = make_project(tmp_path / "tiny")
    (root / "schedule.csv").unlink()
    with pytest.raises(
        InputError,
        match=r"schedule\.csv: file not found \(the plan is required: schedule\.csv, schedule\.xer, schedule\.xml or an IFC work schedule\)",
    ):
        load_project(root)


def test_weights_are_the_task_days():
    assert np.isclose(Task("x", "x", D("2018-06-01"), D("2018-06-10"), ("e",)).days, 10)
