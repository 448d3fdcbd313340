"""End to end from an IFC model in feet with a map conversion and a work schedule of several tasks per element
(written with ifcopenshell.api, extruded solids; builders.write_tiny_ifc): ``run --export`` gives poc.csv with
GlobalIds, progress.ifc (re-opened and validated), issues.bcf (read back with bcf-client) and
schedule_update.csv."""

from __future__ import annotations

from pathlib import Path

import pytest

from progress_pipeline.io.project import load_project
from progress_pipeline.report.ifc_progress import PSET
from progress_pipeline.tools.cli import main
from progress_pipeline_tests.builders import make_ifc_project, read_csv


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = make_ifc_project(tmp_path_factory.mktemp("project") / "tiny-ifc")
    out, lake = tmp_path_factory.mktemp("export"), tmp_path_factory.mktemp("lake")
    assert main(["run", str(root), "--lake", str(lake), "--export", str(out), "--method", "spr811", "--no-report"]) == 0
    return root, out, load_project(root), lake


def test_poc_from_the_ifc_alone_with_global_ids(exported):
    _, out, project, _ = exported
    rows = read_csv(out / "poc.csv")
    assert list(rows[0])[:8] == [
        "element",
        "scan_date",
        "poc",
        "poc_raw",
        "planned_poc",
        "difference",
        "detected",
        "global_id",
    ]
    by = {(r["element"], r["scan_date"]): r for r in rows}
    gids = {e.name: e.global_id for e in project.elements}
    assert all(r["global_id"] == gids[r["element"]] for r in rows)
    # the tiny bridge's known state: abutments and half the deck, then all but the parapet
    assert abs(float(by["Deck", "2018-07-01"]["poc"]) - 50) <= 5 and float(by["Deck", "2018-07-15"]["poc"]) >= 95
    assert float(by["Abutment_S", "2018-07-01"]["poc"]) >= 95 and float(by["Parapet_W", "2018-07-15"]["poc"]) == 0
    # planned from the work schedule: the deck's first 5 of 10 task-days by 07-01, the parapet due by 07-15
    assert float(by["Deck", "2018-07-01"]["planned_poc"]) == 50.0
    assert float(by["Parapet_W", "2018-07-15"]["planned_poc"]) == 100.0
    registration = read_csv(out / "registration.csv")
    assert all(float(r["rmse_m"]) < 0.05 for r in registration)  # coarse = none: the map conversion placed it


def test_lake_design_elements_carry_the_ifc_hash_and_global_ids(exported):
    import hashlib

    from progress_pipeline.io.lake import Lake

    root, _, project, lake_root = exported
    lake = Lake(lake_root)
    stored = lake.read_asset(lake.asset_rel("tiny-bridge-ifc", "design_elements"))
    table = stored.table.to_pydict()
    assert dict(zip(table["element"], table["global_id"])) == {e.name: e.global_id for e in project.elements}
    digest = hashlib.sha256((root / "design" / "tiny-bridge.ifc").read_bytes()).hexdigest()
    assert set(table["sha256"]) == {digest} and set(table["file"]) == {"landing/tiny-bridge-ifc/design/tiny-bridge.ifc"}
    assert "IfcMapConversion to EPSG:2992" in stored.data["design_source"]


def test_owner_files_are_a_lake_asset_and_the_export_is_their_copy(exported):
    """The owner_exports roll-up writes them into the lake (listed with their hashes, lineage names the IFC they
    came from); run --export clones those files, byte for byte."""
    import hashlib

    from progress_pipeline.io.lake import Lake

    _, out, _, lake_root = exported
    lake = Lake(lake_root)
    stored = lake.read_asset(lake.asset_rel("tiny-bridge-ifc", "owner_exports"))
    listing = stored.to_pandas().set_index("name")
    assert set(listing.index) == {"progress.ifc", "issues.bcf", "schedule_update.csv"}
    for name, row in listing.iterrows():
        data = (lake.root / row["file"]).read_bytes()
        assert (
            hashlib.sha256(data).hexdigest() == row["sha256"] == hashlib.sha256((out / name).read_bytes()).hexdigest()
        )
    assert "landing/tiny-bridge-ifc/design/tiny-bridge.ifc" in stored.provenance["sources"]


def test_progress_ifc_reopens_validates_and_carries_the_progress(exported):
    import ifcopenshell
    import ifcopenshell.util.element
    import ifcopenshell.validate

    _, out, _, _ = exported
    model = ifcopenshell.open(str(out / "progress.ifc"))
    log = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(model, log, express_rules=True)
    assert log.statements == []
    poc = {(r["element"], r["scan_date"]): r for r in read_csv(out / "poc.csv")}
    for product in model.by_type("IfcElement"):
        props = ifcopenshell.util.element.get_pset(product, PSET)
        assert props["POC 2018-07-01"] == pytest.approx(float(poc[product.Name, "2018-07-01"]["poc"]))
        assert props["ScanDate"] == "2018-07-15" and props["Status"]
        assert props["PlannedPOC"] == pytest.approx(float(poc[product.Name, "2018-07-15"]["planned_poc"]))
    times = {t.Name: t.TaskTime for t in model.by_type("IfcTask")}
    assert times["Deck stage 1"].ActualStart == "2018-07-01T00:00:00"  # the deck's first half seen on 07-01
    assert times["Deck stage 1"].ActualFinish == "2018-07-01T00:00:00" and times["Deck stage 1"].Completion == 1.0
    assert times["Deck stage 2"].ActualStart == "2018-07-15T00:00:00" and times["Deck stage 2"].Completion == 1.0
    assert times["Parapet"].ActualStart is None and times["Parapet"].Completion is None  # not started


def test_issues_bcf_reads_back_with_a_topic_for_the_element_off_plan(exported):
    from bcf.v2.bcfxml import BcfXml

    _, out, project, _ = exported
    bcf = BcfXml.load(out / "issues.bcf")
    assert bcf.version.version_id == "2.1"
    (topic,) = bcf.topics.values()  # only the parapet: planned 100 %, not built
    parapet = next(e for e in project.elements if e.name == "Parapet_W")
    assert topic.topic.title.startswith("Parapet_W behind plan by 100 points")
    assert topic.topic.creation_author and str(topic.topic.creation_date).startswith("2018-07-15")
    assert topic.header.file[0].filename == "tiny-bridge.ifc"
    (viewpoint,) = topic.viewpoints.values()
    info = viewpoint.visualization_info
    assert [c.ifc_guid for c in info.components.selection.component] == [parapet.global_id]
    # the camera looks at the parapet's centre in the model's engineering coordinates (metres)
    camera = info.perspective_camera
    point = [camera.camera_view_point.x, camera.camera_view_point.y, camera.camera_view_point.z]
    direction = [camera.camera_direction.x, camera.camera_direction.y, camera.camera_direction.z]
    centre = [10.0, 9.75, 5.0]
    t = (centre[0] - point[0]) / direction[0]
    assert [p + t * d for p, d in zip(point, direction)] == pytest.approx(centre, abs=1e-6)


def test_schedule_update_per_task(exported):
    _, out, _, _ = exported
    rows = {r["task_id"]: r for r in read_csv(out / "schedule_update.csv")}
    assert list(next(iter(rows.values())))[:5] == [
        "task_id",
        "name",
        "actual_start",
        "actual_finish",
        "percent_complete",
    ]
    assert rows["T5"]["name"] == "Deck stage 1" and rows["T5"]["actual_finish"] == "2018-07-01"
    assert rows["T6"]["actual_start"] == "2018-07-15" and float(rows["T6"]["percent_complete"]) == 100.0
    assert rows["T7"]["actual_start"] == "" and float(rows["T7"]["percent_complete"]) == 0.0
    assert {r["as_of"] for r in rows.values()} == {"2018-07-15"}


def test_task_completion_spreads_an_element_over_its_tasks_in_plan_order():
    import datetime as dt

    import pandas as pd

    from progress_pipeline.model import Task
    from progress_pipeline.report.schedule_update import task_completion

    D = dt.date.fromisoformat
    tasks = (
        Task("S1", "stage 1", D("2018-06-01"), D("2018-06-03"), ("Deck",)),  # 3 of 10 days: 30 %
        Task("S2", "stage 2", D("2018-06-10"), D("2018-06-16"), ("Deck",)),
    )
    poc = pd.DataFrame(
        {
            "element": ["Deck"] * 3,
            "scan_date": ["2018-06-05", "2018-06-12", "2018-06-20"],
            "poc": [15.0, float("nan"), 65.0],
        }
    )
    done = task_completion(poc, tasks)
    assert done.loc["2018-06-05"].tolist() == pytest.approx([0.5, 0.0])
    assert done.loc["2018-06-12"].tolist() == pytest.approx([0.5, 0.0])  # unknown: the last known value
    assert done.loc["2018-06-20"].tolist() == pytest.approx([1.0, 0.5])


def test_ifc2x3_model_is_read_and_gets_its_progress_property_set(tmp_path):
    # IFC2X3 (owner history on every rooted entity, the writer supplies its own): a 2 x 1 x 3 m extruded pier
    import ifcopenshell
    import ifcopenshell.guid
    import ifcopenshell.util.element
    import ifcopenshell.validate
    import numpy as np
    import pandas as pd

    from progress_pipeline.config import ProjectConfig
    from progress_pipeline.io.ifc import read_ifc_design
    from progress_pipeline.model import Project
    from progress_pipeline.report.ifc_progress import write_progress_ifc

    m = ifcopenshell.file(schema="IFC2X3")
    person = m.createIfcPerson(None, "author", None, None, None, None, None, None)
    org = m.createIfcOrganization(None, "owner", None, None, None)
    history = m.createIfcOwnerHistory(
        m.createIfcPersonAndOrganization(person, org, None),
        m.createIfcApplication(org, "1", "test", "test"),
        None,
        "ADDED",
        None,
        None,
        None,
        0,
    )
    origin = m.createIfcAxis2Placement3D(m.createIfcCartesianPoint((0.0, 0.0, 0.0)), None, None)
    context = m.createIfcGeometricRepresentationContext(None, "Model", 3, 1e-5, origin, None)
    units = m.createIfcUnitAssignment([m.createIfcSIUnit(None, "LENGTHUNIT", "MILLI", "METRE")])
    m.createIfcProject(ifcopenshell.guid.new(), history, "p", None, None, None, None, [context], units)
    profile = m.createIfcRectangleProfileDef(
        "AREA", None, m.createIfcAxis2Placement2D(m.createIfcCartesianPoint((0.0, 0.0)), None), 2000.0, 1000.0
    )
    solid = m.createIfcExtrudedAreaSolid(profile, origin, m.createIfcDirection((0.0, 0.0, 1.0)), 3000.0)
    shape = m.createIfcShapeRepresentation(context, "Body", "SweptSolid", [solid])
    m.createIfcColumn(
        ifcopenshell.guid.new(),
        history,
        "Pier",
        None,
        None,
        m.createIfcLocalPlacement(None, origin),
        m.createIfcProductDefinitionShape(None, None, [shape]),
        None,
    )
    path = tmp_path / "pier.ifc"
    m.write(str(path))
    design = read_ifc_design(path)
    (pier,) = design.elements
    np.testing.assert_allclose(np.ptp(pier.vertices, axis=0), [2.0, 1.0, 3.0], atol=1e-9)
    poc = pd.DataFrame(
        {
            "element": ["Pier"],
            "scan_date": ["2018-07-01"],
            "poc": [40.0],
            "planned_poc": [50.0],
            "difference": [-10.0],
            "detected": [True],
        }
    )
    project = Project(
        tmp_path,
        ProjectConfig(name="x"),
        design.elements,
        pd.DataFrame(),
        (),
        None,
        (),
        np.zeros(3),
        np.zeros(3),
        design_source=design.source,
    )
    out = write_progress_ifc(poc, project, tmp_path / "progress.ifc")
    reopened = ifcopenshell.open(str(out))
    log = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(reopened, log)
    assert log.statements == []
    props = ifcopenshell.util.element.get_pset(reopened.by_type("IfcColumn")[0], PSET)
    assert props["POC"] == 40.0 and props["Status"] == "in-progress"


def test_a_revised_ifc_rematerializes_the_design_assets_and_the_earlier_model_is_kept(exported, tmp_path):
    """The design revised and saved under a new name: the landing copy holds only the new model (the earlier one
    moved under withdrawn/), the design assets carry the new model's hash and file, and the run succeeds."""
    import hashlib
    import shutil

    import ifcopenshell

    from progress_pipeline.io.lake import Lake

    root, _, _, lake_root = exported
    root, lake_root = (
        Path(shutil.copytree(root, tmp_path / "project")),
        Path(shutil.copytree(lake_root, tmp_path / "lake")),
    )
    old = root / "design" / "tiny-bridge.ifc"
    old_sha = hashlib.sha256(old.read_bytes()).hexdigest()
    model = ifcopenshell.open(str(old))
    model.by_type("IfcProject")[0].Description = "revision B"
    model.write(str(root / "design" / "tiny-bridge-rev-b.ifc"))
    old.unlink()
    new_sha = hashlib.sha256((root / "design" / "tiny-bridge-rev-b.ifc").read_bytes()).hexdigest()
    assert main(["run", str(root), "--lake", str(lake_root), "--method", "spr811", "--no-report"]) == 0
    lake = Lake(lake_root)
    landing = lake.landing_dir("tiny-bridge-ifc")
    assert sorted(p.name for p in (landing / "design").iterdir()) == ["tiny-bridge-rev-b.ifc"]
    kept = list((landing / "withdrawn").rglob("tiny-bridge.ifc"))
    assert len(kept) == 1 and hashlib.sha256(kept[0].read_bytes()).hexdigest() == old_sha
    table = lake.read_asset(lake.asset_rel("tiny-bridge-ifc", "design_elements")).table.to_pydict()
    assert set(table["sha256"]) == {new_sha}
    assert set(table["file"]) == {"landing/tiny-bridge-ifc/design/tiny-bridge-rev-b.ifc"}
