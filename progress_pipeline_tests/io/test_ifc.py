"""IFC design models: each buildingSMART sample read (real geometry against its own dimensions) or refused with
its line; units and map conversions; element names; the project folder rules for design/<anything>.ifc."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from progress_pipeline.errors import InputError
from progress_pipeline.io.ifc import read_ifc_design
from progress_pipeline.io.project import load_project
from progress_pipeline.method.transforms import apply
from progress_pipeline.stages import coarse_registration
from progress_pipeline_tests.builders import ELEMENTS, FOOT, GEOREF, make_ifc_project, make_project, write_tiny_ifc
from progress_pipeline_tests.conftest import IFC_FIXTURES

FIXTURES = {p.name: p for p in IFC_FIXTURES}
needs_fixtures = pytest.mark.skipif(not FIXTURES, reason="../shared/fixtures/ifc not found (buildingSMART samples)")


def fixture(name: str) -> Path:
    return FIXTURES[name]


def mesh(element) -> trimesh.Trimesh:
    return trimesh.Trimesh(element.vertices, element.faces, process=False)


# What each sample gives: element names (Name, or IfcType-GlobalId without one), and the warning lines.
EXPECTED = {
    "beam-curved-i-shape-tessellated.ifc": (["Beam 2"], []),
    "column-extruded-solid.ifc": (["IPE200"], []),
    "construction-scheduling-task.ifc": (["Slab #1", "Wall #1", "Wall #2", "Wall #3", "Wall #4"], []),
    "geographic-referencing-rigid-operation.ifc": (
        ["Cube"],
        ["without body geometry left out: Footprint", "geographic CRS EPSG:4258"],
    ),
    "slab-extruded-solid.ifc": (["IfcSlab-1wAj$J2Az2V8wnBiVYd3bU"], []),
    "wall-extruded-solid.ifc": (["IfcWall-0DWgwt6o1FOx7466fPk$jl"], []),
}


@needs_fixtures
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_every_buildingsmart_sample_is_read_or_refused_with_its_line(name):
    design = read_ifc_design(fixture(name))
    names, warnings = EXPECTED[name]
    assert [e.name for e in design.elements] == names
    assert len(design.warnings) == len(warnings)
    for line, expected in zip(design.warnings, warnings):
        assert expected in line and line.startswith(str(fixture(name))) and "\n" not in line
    for e in design.elements:
        m = mesh(e)
        assert m.is_watertight and m.volume > 0 and e.global_id and len(e.global_id) == 22


@needs_fixtures
def test_slab_extruded_solid_has_its_profile_area_and_thickness():
    # An IfcArbitraryClosedProfileDef of a 1000 x 4000 mm rectangle with two circular arcs bulging 400 mm out of
    # its 4000 mm sides (radius 5200 mm), extruded 200 mm downwards from z = 0, in millimetres.
    (slab,) = read_ifc_design(fixture("slab-extruded-solid.ifc")).elements
    radius, sagitta = 5.2, 0.4
    segment = radius**2 * math.acos((radius - sagitta) / radius) - (radius - sagitta) * math.sqrt(
        2 * radius * sagitta - sagitta**2
    )
    area = 1.0 * 4.0 + 2 * segment
    m = mesh(slab)
    assert m.volume == pytest.approx(area * 0.2, rel=2e-3)  # the arcs are tessellated
    np.testing.assert_allclose(slab.vertices.min(axis=0), [-0.4, 0.0, -0.2], atol=2e-3)
    np.testing.assert_allclose(slab.vertices.max(axis=0), [1.4, 4.0, 0.0], atol=2e-3)
    top = m.area_faces[m.face_normals[:, 2] > 0.99].sum()
    assert top == pytest.approx(area, rel=2e-3)


@needs_fixtures
def test_wall_and_column_extrusions_in_millimetres_are_metres():
    (wall,) = read_ifc_design(fixture("wall-extruded-solid.ifc")).elements
    np.testing.assert_allclose(np.ptp(wall.vertices, axis=0), [5.0, 0.27, 2.0], atol=1e-9)
    assert mesh(wall).volume == pytest.approx(5.0 * 0.27 * 2.0, rel=1e-9)
    (column,) = read_ifc_design(fixture("column-extruded-solid.ifc")).elements
    np.testing.assert_allclose(np.ptp(column.vertices, axis=0), [0.2, 0.1, 2.0], atol=1e-9)  # IPE 200: 200 x 100 mm
    assert mesh(column).volume == pytest.approx(28.48e-4 * 2.0, rel=0.02)  # IPE 200 section 28.48 cm^2


@needs_fixtures
def test_scheduling_sample_in_inches_is_placed_in_metres():
    design = read_ifc_design(fixture("construction-scheduling-task.ifc"))
    assert design.source.length_unit_m == pytest.approx(0.0254)
    slab = next(e for e in design.elements if e.name == "Slab #1")
    # 288 x 192 x 6 in, at the building's placement (576, 240, 48) in
    np.testing.assert_allclose(slab.vertices.min(axis=0), np.array([576, 240, 48]) * 0.0254, atol=1e-9)
    np.testing.assert_allclose(np.ptp(slab.vertices, axis=0), np.array([288, 192, 6]) * 0.0254, atol=1e-9)


@needs_fixtures
def test_tessellated_beam_keeps_its_triangles():
    (beam,) = read_ifc_design(fixture("beam-curved-i-shape-tessellated.ifc")).elements
    assert len(beam.faces) == 8112
    np.testing.assert_allclose(np.ptp(beam.vertices, axis=0), [2.19, 10.152, 0.6], atol=1e-3)


@needs_fixtures
def test_geographic_rigid_operation_cannot_serve_coarse_none():
    with pytest.raises(InputError, match="geographic CRS EPSG:4258") as err:
        read_ifc_design(fixture("geographic-referencing-rigid-operation.ifc"), coarse="none")
    assert str(err.value).startswith(str(fixture("geographic-referencing-rigid-operation.ifc")))
    assert "\n" not in str(err.value)


@needs_fixtures
def test_map_conversion_places_the_sample_cube_at_its_eastings_and_northings(tmp_path):
    # The georeferencing sample's cube (3 x 4 x 1.5 m centred at x = 1 m) with its rigid operation to a
    # geographic CRS replaced by an IfcMapConversion to a projected one: 30 degrees, scale 1.
    import ifcopenshell

    model = ifcopenshell.open(str(fixture("geographic-referencing-rigid-operation.ifc")))
    for op in model.by_type("IfcRigidOperation"):
        model.remove(op)
    context = model.by_type("IfcGeometricRepresentationContext")[0]
    metre = next(u for u in model.by_type("IfcSIUnit") if u.UnitType == "LENGTHUNIT")
    crs = model.createIfcProjectedCRS("EPSG:3794", None, None, None, None, None, metre)
    a = math.radians(30)
    model.createIfcMapConversion(context, crs, 430000.0, 135000.0, 475.0, math.cos(a), math.sin(a), None)
    path = tmp_path / "cube.ifc"
    model.write(str(path))
    design = read_ifc_design(path, coarse="none")
    (cube,) = design.elements
    R = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    corners = np.array([[x, y, z] for x in (-0.5, 2.5) for y in (-2.0, 2.0) for z in (0.0, 1.5)])
    expected = corners @ R.T + [430000.0, 135000.0, 475.0]
    got = np.unique(np.round(apply(design.source.to_world, cube.vertices), 6), axis=0)  # the model's axes, placed
    np.testing.assert_allclose(np.sort(got, axis=0), np.sort(expected, axis=0), atol=1e-6)
    assert design.source.conversion == "IfcMapConversion" and design.source.target_crs == "EPSG:3794"
    assert "E 430000.000 N 135000.000 H 475.000" in design.source.describe()
    assert [w for w in design.warnings if "geographic" in w] == []


def test_model_in_feet_lands_where_the_scans_crs_has_it(tmp_path):
    # written with ifcopenshell.api in feet, a map conversion to metres with Scale 0.3048
    design = read_ifc_design(write_tiny_ifc(tmp_path / "tiny.ifc"), coarse="none")
    assert design.source.length_unit_m == pytest.approx(FOOT) and design.source.scale == (1.0, 1.0, 1.0)
    for e in design.elements:
        lo, hi = ELEMENTS[e.name]
        box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        got = np.unique(np.round(e.vertices, 9), axis=0)
        np.testing.assert_allclose(np.sort(got, axis=0), np.sort(box, axis=0), atol=1e-9)  # metres, own axes
        placed = np.unique(np.round(apply(design.source.to_world, e.vertices), 6), axis=0)
        np.testing.assert_allclose(np.sort(placed, axis=0), np.sort(apply(GEOREF, box), axis=0), atol=1e-6)


def test_repeated_names_get_their_global_ids(tmp_path):
    import ifcopenshell

    path = write_tiny_ifc(tmp_path / "tiny.ifc")
    model = ifcopenshell.open(str(path))
    for name in ("Abutment_N", "Abutment_S"):
        next(p for p in model.by_type("IfcWall") if p.Name == name).Name = "Abutment"
    model.by_type("IfcSlab")[0].Name = "  deck/slab\t1 "
    model.write(str(path))
    design = read_ifc_design(path)
    gids = {e.name: e.global_id for e in design.elements}
    walls = [n for n in gids if n.startswith("Abutment-")]
    assert len(walls) == 2 and all(n == f"Abutment-{gids[n]}" for n in walls)
    assert "deck_slab 1" in gids  # whitespace collapsed, path separators replaced


def test_unreadable_and_unsupported_files_fail_with_one_line(tmp_path):
    garbage = tmp_path / "garbage.ifc"
    garbage.write_text("this is not STEP\n")
    with pytest.raises(InputError, match="cannot read IFC") as err:
        read_ifc_design(garbage)
    assert str(err.value).startswith(str(garbage)) and "\n" not in str(err.value)
    text = write_tiny_ifc(tmp_path / "tiny.ifc").read_text()
    other = tmp_path / "other.ifc"
    other.write_text(text.replace("FILE_SCHEMA(('IFC4'))", "FILE_SCHEMA(('IFC4X1'))"))
    with pytest.raises(InputError, match="unsupported IFC schema") as err:
        read_ifc_design(other)
    assert "\n" not in str(err.value)
    empty = tmp_path / "empty.ifc"
    empty.write_text("")
    with pytest.raises(InputError, match="empty IFC file"):
        read_ifc_design(empty)


@needs_fixtures
def test_a_model_without_body_geometry_is_refused(tmp_path):
    import ifcopenshell

    model = ifcopenshell.open(str(fixture("geographic-referencing-rigid-operation.ifc")))
    model.remove(next(p for p in model.by_type("IfcBuiltElement") if p.Name == "Cube"))
    path = tmp_path / "footprint-only.ifc"
    model.write(str(path))
    with pytest.raises(InputError, match="no element with body geometry"):
        read_ifc_design(path)


def test_project_folder_with_an_ifc_design(tmp_path):
    root = make_ifc_project(tmp_path / "p")
    project = load_project(root)
    assert project.design_source.kind == "ifc" and project.design_source.schedule == "ifc"
    assert project.files["design/tiny-bridge.ifc"] == root / "design" / "tiny-bridge.ifc"
    assert all(e.global_id for e in project.elements) and len(project.elements) == 4
    # coarse = none with a map conversion: the design keeps its axes (origin at its lowest corner, 0 here), the
    # scan origin is that corner placed in the CRS, and the conversion is the coarse transform between them
    np.testing.assert_array_equal(project.design_origin, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(project.scan_origin, np.round(GEOREF[:3, 3]))
    coarse = coarse_registration(
        project.config, None, project.epochs, project.scan_origin, None, root / "scans", project.crs_transform
    )
    corner = np.array([[20.0, 10.0, 5.5]])
    np.testing.assert_allclose(
        apply(coarse.transform, corner - project.design_origin) + project.scan_origin, apply(GEOREF, corner), atol=1e-6
    )


def test_design_folder_holds_one_model_or_meshes(tmp_path):
    root = make_ifc_project(tmp_path / "p")
    shutil.copy(root / "design" / "tiny-bridge.ifc", root / "design" / "second.ifc")
    with pytest.raises(InputError, match=r"design: holds 2 IFC models \(second\.ifc, tiny-bridge\.ifc\); give one"):
        load_project(root)
    (root / "design" / "second.ifc").unlink()
    stl_root = make_project(tmp_path / "stl")
    shutil.copy(stl_root / "design" / "Deck.stl", root / "design" / "Deck.stl")
    with pytest.raises(InputError, match=r"holds an IFC model \(tiny-bridge\.ifc\) and other files \(Deck\.stl\)"):
        load_project(root)
