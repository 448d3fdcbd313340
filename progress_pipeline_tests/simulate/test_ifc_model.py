"""The demo bridge as an IFC 4.3 model: valid, the same meshes as the STLs once placed, Table 5.4 on every scan
date from its work schedule, the demo's precedence from its sequences; ``design="ifc"`` folders load alone."""

from __future__ import annotations

import numpy as np
import pytest

from progress_pipeline.io.ifc import read_ifc_design
from progress_pipeline.io.project import load_project
from progress_pipeline.io.schedules import element_precedence, planned_schedule, read_ifc_schedule
from progress_pipeline.method.planning import planned_poc
from progress_pipeline.simulate import generate_demo_project
from progress_pipeline.simulate.bridge import design_elements, get_layout
from progress_pipeline.simulate.georef import Georef
from progress_pipeline.simulate.ifc_model import write_bridge_ifc
from progress_pipeline.simulate.timeline import DATES, PLANNED, PRECEDENCE


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    return write_bridge_ifc(tmp_path_factory.mktemp("ifc") / "bridge.ifc", get_layout("truax"), Georef(), "demo")


def test_the_model_is_valid_ifc_4_3_with_a_bridge(model_path):
    import ifcopenshell
    import ifcopenshell.validate

    model = ifcopenshell.open(str(model_path))
    log = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(model, log)
    assert log.statements == []
    assert model.schema_identifier == "IFC4X3_ADD2"
    assert len(model.by_type("IfcBridge")) == 1 and len(model.by_type("IfcBridgePart")) == 3
    assert all(len(p.Representation.Representations[0].Items[0].CoordIndex) > 0 for p in model.by_type("IfcElement"))
    assert len(model.by_type("IfcTriangulatedFaceSet")) == 12


def test_elements_are_the_stl_meshes_and_the_map_conversion_is_the_georeference(model_path):
    design = read_ifc_design(model_path, coarse="none")
    meshes = design_elements("truax")
    assert sorted(e.name for e in design.elements) == sorted(meshes)
    for e in design.elements:
        v, _ = meshes[e.name]
        np.testing.assert_allclose(
            np.unique(np.round(e.vertices, 9), axis=0), np.unique(np.round(v, 9), axis=0), atol=1e-9
        )
    np.testing.assert_allclose(design.source.to_world, Georef().matrix(), atol=1e-9)


def test_work_schedule_gives_table_5_4_and_sequences_give_the_precedence(model_path):
    design = read_ifc_design(model_path, coarse="none")
    schedule = read_ifc_schedule(design.model, model_path, design.element_of)
    plan = planned_schedule(schedule.tasks)
    for element, values in PLANNED.items():
        assert [planned_poc(plan, element, d) for d in DATES] == [float(v) for v in values], element
    pairs, warnings = element_precedence(schedule)
    assert set(pairs) == set(PRECEDENCE) and len(pairs) == len(PRECEDENCE) and warnings == []


def test_ifc_demo_folder_has_the_model_and_no_csv(tmp_path):
    root = generate_demo_project(tmp_path / "demo-ifc", dates=["2018-07-24"], points_per_epoch=20_000, design="ifc")
    assert sorted(p.name for p in root.iterdir()) == ["design", "project.toml", "scans", "truth"]
    assert [p.name for p in (root / "design").iterdir()] == ["truax-creek-demo-ifc.ifc"]
    project = load_project(root)
    assert project.config.registration.coarse == "none" and project.warnings == ()
    assert planned_poc(project.schedule, "Deck", "2018-07-24") == 100.0
    assert set(project.precedence) == set(PRECEDENCE)


def test_same_arguments_write_the_same_bytes(model_path, tmp_path):
    again = write_bridge_ifc(tmp_path / "bridge.ifc", get_layout("truax"), Georef(), "demo")
    assert again.read_bytes() == model_path.read_bytes()


def test_the_demo_from_ifc_registers_and_measures_as_the_demo_from_stl(tmp_path):
    """Issue 19's acceptance on the demo's 06-22 (the date the two differed on: poses 3.4 mm apart,
    BridgeEndPanel_S 40/38, Wingwall_NR 98/100): the STLs hold float32 vertices, the IFC float64 ones, and the
    IFC's map conversion crops the scan 2 mm wider than the control points do; neither may move the answer."""
    from progress_pipeline.method.transforms import pose_gap
    from progress_pipeline.tools.offset_sweep import run_case  # the stages as the assets compose them

    runs = {}
    for design in ("stl", "ifc"):
        folder = generate_demo_project(tmp_path / design, preset="test", dates=["2018-06-22"], design=design)
        project = load_project(folder)
        row, poc = run_case(folder, "coverage")
        transform = np.array(row["transform"].split(), dtype=float).reshape(4, 4)
        vertices = np.vstack([e.vertices for e in project.elements])
        runs[design] = transform, project.scan_origin, vertices, poc.set_index("element")[["poc_raw", "poc"]]
    (stl, stl_origin, vertices, stl_poc), (ifc, ifc_origin, _, ifc_poc) = runs["stl"], runs["ifc"]
    gap, _ = pose_gap(ifc, stl, vertices, shift=stl_origin - ifc_origin)  # the two local origins differ
    assert gap < 1e-4, f"poses {gap * 1000:.2f} mm apart"
    assert stl_poc.sort_index().equals(ifc_poc.sort_index())
