"""Builders the tests share (not tests themselves): box meshes and the tiny-bridge project folder.

The tiny bridge: four box elements (two abutments, a deck, a parapet), two dates with two passes each (one LAS, one
LAZ) of a noisy scan in a rotated state-plane-like frame with a few cm of drift, control points, a schedule and a
precedence. ``conftest.py`` exposes it as the ``tiny_project`` fixture."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from progress_pipeline.io.meshes import write_stl
from progress_pipeline.io.scans import write_las
from progress_pipeline.method.sampling import sample_triangles
from progress_pipeline.method.transforms import apply, from_rotation_translation

# The 12 triangles of a box over its 8 corners (corner i has bit 0 -> x max, bit 1 -> y max,
# bit 2 -> z max), wound counter-clockwise seen from outside so normals point outward.
_BOX_FACES = np.array(
    [
        [0, 2, 3],
        [0, 3, 1],  # z min (bottom), normal -z
        [4, 5, 7],
        [4, 7, 6],  # z max (top), normal +z
        [0, 1, 5],
        [0, 5, 4],  # y min, normal -y
        [2, 6, 7],
        [2, 7, 3],  # y max, normal +y
        [0, 4, 6],
        [0, 6, 2],  # x min, normal -x
        [1, 3, 7],
        [1, 7, 5],  # x max, normal +x
    ],
    dtype=np.int64,
)


def box_mesh(min_corner, max_corner) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (8, 3) float64, faces (12, 3) int64) of an axis-aligned box, outward normals."""
    lo = np.asarray(min_corner, dtype=np.float64)
    hi = np.asarray(max_corner, dtype=np.float64)
    bits = (np.arange(8)[:, None] >> np.arange(3)) & 1
    vertices = np.where(bits == 1, hi, lo)
    return vertices, _BOX_FACES.copy()


def write_box_stl(path: Path, min_corner, max_corner) -> Path:
    """Write a 12-triangle box as binary STL (float32: use corners exactly representable in float32)."""
    vertices, faces = box_mesh(min_corner, max_corner)
    write_stl(Path(path), vertices, faces)
    return Path(path)


# Design frame (local). Deck on two abutments; a parapet along one edge.
ELEMENTS = {
    "Abutment_S": ((0.0, 0.0, 0.0), (1.5, 10.0, 4.0)),
    "Abutment_N": ((18.5, 0.0, 0.0), (20.0, 10.0, 4.0)),
    "Deck": ((0.0, 0.0, 4.0), (20.0, 10.0, 4.5)),
    "Parapet_W": ((0.0, 9.5, 4.5), (20.0, 10.0, 5.5)),
}
# Scan frame: state-plane-like metres, rotated 25 degrees.
GEOREF = from_rotation_translation(
    Rotation.from_euler("z", 25, degrees=True).as_matrix(), [2_345_678.0, 456_789.0, 70.0]
)
DRIFT = from_rotation_translation(
    Rotation.from_euler("zyx", [0.05, 0.01, -0.01], degrees=True).as_matrix(), [0.02, -0.015, 0.01]
)


def built_part(name: str, date: str) -> tuple[tuple, tuple] | None:
    """The as-built state: abutments and half the deck (along x) on day 1; everything but the parapet on day 2."""
    lo, hi = ELEMENTS[name]
    if name == "Parapet_W":
        return None
    if name == "Deck" and date == "2018-07-01":
        return lo, (10.0, hi[1], hi[2])
    return lo, hi


def scan_points(date: str, rng) -> np.ndarray:
    meshes = []
    for name in ELEMENTS:
        part = built_part(name, date)
        if part:
            v, f = box_mesh(*part)
            meshes.append(trimesh.Trimesh(v, f, process=False))
    points = []
    for mesh in meshes:
        p, _ = sample_triangles(mesh.vertices, mesh.faces, 0.06)
        points.append(p + rng.normal(0, 0.01, p.shape))  # ~1 cm noise, random positions
    ground = np.column_stack([rng.uniform(-10, 30, 30000), rng.uniform(-10, 20, 30000), np.full(30000, -0.5)])
    return apply(GEOREF @ DRIFT, np.vstack(points + [ground]))  # drift about the site, not the CRS origin


def make_project(root: Path, *, extra_schedule_row: str = "", points_scale: float = 1.0) -> Path:
    (root / "design").mkdir(parents=True)
    (root / "scans").mkdir()
    for name, (lo, hi) in ELEMENTS.items():
        write_box_stl(root / "design" / f"{name}.stl", lo, hi)
    # 6 cm sampling keeps the faithful (slow) point-to-point ICP to seconds in tests
    (root / "project.toml").write_text(
        'name = "tiny-bridge"\nunits = "m"\n[registration]\ncoarse = "control-points"\n[sampling]\nspacing = 0.06\n'
    )
    schedule = ["element,date,planned_poc"]
    for name in ELEMENTS:
        schedule += [
            f"{name},2018-07-01,{50 if name == 'Deck' else (0 if name == 'Parapet_W' else 100)}",
            f"{name},2018-07-15,{0 if name == 'Parapet_W' else 100}",
        ]
    (root / "schedule.csv").write_text("\n".join(schedule) + "\n" + extra_schedule_row)
    (root / "precedence.csv").write_text("predecessor,successor\nAbutment_S,Deck\nAbutment_N,Deck\nDeck,Parapet_W\n")
    corners = np.array([[0, 0, 4.5], [20, 0, 4.5], [20, 10, 4.5], [0, 10, 4.5], [0, 0, 0]], float)
    picked = apply(GEOREF, corners) + np.random.default_rng(5).normal(0, 0.005, corners.shape)
    rows = ["design_x,design_y,design_z,scan_x,scan_y,scan_z"] + [
        ",".join(f"{v:.4f}" for v in [*d, *s]) for d, s in zip(corners, picked)
    ]
    (root / "control_points.csv").write_text("\n".join(rows) + "\n")
    rng = np.random.default_rng(11)
    for _i, date in enumerate(["2018-07-01", "2018-07-15"]):
        pts = scan_points(date, rng)
        half = len(pts) // 2
        # two passes per date, one LAS and one LAZ; the file origin is a rounded georeferenced corner
        write_las(root / "scans" / f"{date}_pass1.las", pts[:half] - GEOREF[:3, 3], GEOREF[:3, 3])
        write_las(root / "scans" / f"{date}_pass2.laz", pts[half:] - GEOREF[:3, 3], GEOREF[:3, 3])
    return root


def read_csv(path: Path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------------- the tiny bridge as an IFC model

FOOT = 0.3048
# Tasks of the tiny bridge's work schedule: (name, start, finish, elements). Several tasks per element (forms and
# pour of each abutment; the deck in two stages), so that on 2018-07-01 the deck's first 5 of 10 task-days are
# done (planned 50 %); the parapet is planned complete by 2018-07-15 but not built (100 points behind).
IFC_TASKS = (
    ("A-S forms", "2018-06-11", "2018-06-15", ("Abutment_S",)),
    ("A-S pour", "2018-06-18", "2018-06-22", ("Abutment_S",)),
    ("A-N forms", "2018-06-11", "2018-06-15", ("Abutment_N",)),
    ("A-N pour", "2018-06-18", "2018-06-22", ("Abutment_N",)),
    ("Deck stage 1", "2018-06-25", "2018-06-29", ("Deck",)),
    ("Deck stage 2", "2018-07-09", "2018-07-13", ("Deck",)),
    ("Parapet", "2018-07-14", "2018-07-15", ("Parapet_W",)),  # planned done by the second scan: off plan
)
# (predecessor task, successor task, IfcSequenceEnum, lag as IfcDuration or None)
IFC_SEQUENCES = (
    ("A-S pour", "Deck stage 1", "FINISH_START", None),
    ("A-N pour", "Deck stage 1", "FINISH_START", "P1D"),
    ("A-S forms", "A-S pour", "FINISH_START", None),
    ("Deck stage 2", "Parapet", "FINISH_START", None),
    ("Deck stage 1", "Deck stage 2", "START_START", "P10D"),  # one element: no element precedence
)


def write_tiny_ifc(path: Path, schema: str = "IFC4") -> Path:
    """The tiny bridge written with ifcopenshell.api as a model in feet: extruded rectangles (IfcExtrudedAreaSolid,
    not the demo's tessellation), an IfcMapConversion to the scans' CRS (GEOREF, metres) and a work schedule."""
    import ifcopenshell
    import ifcopenshell.api.aggregate
    import ifcopenshell.api.context
    import ifcopenshell.api.georeference
    import ifcopenshell.api.root
    import ifcopenshell.api.sequence
    import ifcopenshell.api.spatial
    import ifcopenshell.api.unit

    model = ifcopenshell.api.project.create_file(version=schema)
    project = ifcopenshell.api.root.create_entity(model, ifc_class="IfcProject", name="Tiny bridge")
    foot = ifcopenshell.api.unit.add_conversion_based_unit(model, name="foot")
    ifcopenshell.api.unit.assign_unit(model, units=[foot])
    context = ifcopenshell.api.context.add_context(model, context_type="Model")
    body = ifcopenshell.api.context.add_context(
        model, context_type="Model", context_identifier="Body", target_view="MODEL_VIEW", parent=context
    )
    ifcopenshell.api.georeference.add_georeferencing(model)
    angle = np.arctan2(GEOREF[1, 0], GEOREF[0, 0])
    ifcopenshell.api.georeference.edit_georeferencing(
        model,
        projected_crs={
            "Name": "EPSG:2992",
            "MapUnit": ifcopenshell.api.unit.add_si_unit(model, unit_type="LENGTHUNIT"),
        },
        coordinate_operation={
            "Eastings": float(GEOREF[0, 3]),  # map units (metres)
            "Northings": float(GEOREF[1, 3]),
            "OrthogonalHeight": float(GEOREF[2, 3]),
            "XAxisAbscissa": float(np.cos(angle)),
            "XAxisOrdinate": float(np.sin(angle)),
            "Scale": FOOT,  # engineering feet -> map metres
        },
    )
    site = ifcopenshell.api.root.create_entity(model, ifc_class="IfcSite", name="Site")
    ifcopenshell.api.aggregate.assign_object(model, relating_object=project, products=[site])
    classes = {"Abutment_S": "IfcWall", "Abutment_N": "IfcWall", "Deck": "IfcSlab", "Parapet_W": "IfcRailing"}
    products = {}
    for name, (lo, hi) in ELEMENTS.items():
        lo_ft, hi_ft = np.asarray(lo) / FOOT, np.asarray(hi) / FOOT
        product = ifcopenshell.api.root.create_entity(model, ifc_class=classes[name], name=name)
        origin = model.createIfcAxis2Placement3D(model.createIfcCartesianPoint([float(v) for v in lo_ft]))
        product.ObjectPlacement = model.createIfcLocalPlacement(None, origin)
        size = hi_ft - lo_ft
        centre = model.createIfcAxis2Placement2D(model.createIfcCartesianPoint([size[0] / 2, size[1] / 2]))
        profile = model.createIfcRectangleProfileDef("AREA", None, centre, float(size[0]), float(size[1]))
        solid = model.createIfcExtrudedAreaSolid(
            profile,
            model.createIfcAxis2Placement3D(model.createIfcCartesianPoint([0.0, 0.0, 0.0])),
            model.createIfcDirection([0.0, 0.0, 1.0]),
            float(size[2]),
        )
        shape = model.createIfcShapeRepresentation(body, "Body", "SweptSolid", [solid])
        product.Representation = model.createIfcProductDefinitionShape(None, None, [shape])
        products[name] = product
    ifcopenshell.api.spatial.assign_container(model, relating_structure=site, products=list(products.values()))
    schedule = ifcopenshell.api.sequence.add_work_schedule(model, name="Construction")
    tasks = {}
    for k, (name, _start, _finish, elements) in enumerate(IFC_TASKS):
        task = ifcopenshell.api.sequence.add_task(model, work_schedule=schedule, name=name, identification=f"T{k + 1}")
        for element in elements:
            ifcopenshell.api.sequence.assign_product(model, relating_product=products[element], related_object=task)
        tasks[name] = task
    for pred, succ, kind, lag in IFC_SEQUENCES:
        rel = ifcopenshell.api.sequence.assign_sequence(
            model, relating_process=tasks[pred], related_process=tasks[succ], sequence_type=kind
        )
        if lag:
            ifcopenshell.api.sequence.assign_lag_time(model, rel_sequence=rel, lag_value=lag, duration_type="WORKTIME")
    # Times last, set directly: the API's sequence edits cascade dates to successors.
    for name, start, finish, _elements in IFC_TASKS:
        time = ifcopenshell.api.sequence.add_task_time(model, task=tasks[name])
        time.ScheduleStart, time.ScheduleFinish = f"{start}T08:00:00", f"{finish}T17:00:00"
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    model.write(str(path))
    return Path(path)


def make_ifc_project(root: Path) -> Path:
    """The tiny bridge with its design as an IFC model in feet (``write_tiny_ifc``) and no CSVs: the plan and
    precedence come from the model's work schedule, and its map conversion puts it in the scans' CRS."""
    make_project(root)
    for path in (root / "design").iterdir():
        path.unlink()
    for name in ("schedule.csv", "precedence.csv", "control_points.csv"):
        (root / name).unlink()
    write_tiny_ifc(root / "design" / "tiny-bridge.ifc")
    (root / "project.toml").write_text(
        'name = "tiny-bridge-ifc"\nunits = "m"\n[registration]\ncoarse = "none"\n[sampling]\nspacing = 0.06\n'
    )
    return root
