"""progress_pipeline.io.project.load_project on small project folders with state-plane coordinates."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

from progress_pipeline.config import UNIT_TO_METRES
from progress_pipeline.errors import ConfigError, InputError
from progress_pipeline.io.project import load_project
from progress_pipeline.io.scans import read_epoch, write_las
from progress_pipeline_tests.builders import box_mesh, write_box_stl

US_FT = UNIT_TO_METRES["us-ft"]

# Oregon-north-like state-plane feet. STL is float32, whose spacing at 7.6e6 is 0.5: these corners are
# exact in float32; the OBJ element carries sub-foot float64 coordinates.
BOXES = {
    "abutment-a": ((7_612_340.0, 690_120.0, 250.0), (7_612_345.0, 690_160.0, 262.0)),
    "abutment-b": ((7_612_440.0, 690_120.0, 250.0), (7_612_445.0, 690_160.0, 262.0)),
}
DECK = ((7_612_339.875, 690_119.625, 262.0), (7_612_446.125, 690_160.375, 264.5))
CONTROL = [  # design (state plane ft) -> scan (the scanner's local ft frame)
    (7_612_340.0, 690_120.0, 262.0, 1_000.0, 2_000.0, 12.0),
    (7_612_445.0, 690_120.0, 262.0, 1_105.0, 2_000.0, 12.0),
    (7_612_445.0, 690_160.0, 262.0, 1_105.0, 2_040.0, 12.0),
    (7_612_340.0, 690_160.0, 264.5, 1_000.0, 2_040.0, 14.5),
]


def make_project(root, coarse="control-points", units="us-ft", precedence=True, control=True, scans=True):
    """A three-element bridge project folder; returns its root."""
    (root / "design").mkdir(parents=True)
    (root / "project.toml").write_text(
        f'name = "test-bridge"\nunits = "{units}"\n[registration]\ncoarse = "{coarse}"\n'
    )
    for name, (lo, hi) in BOXES.items():
        write_box_stl(root / "design" / f"{name}.stl", lo, hi)
    v, f = box_mesh(*DECK)
    (root / "design" / "deck.obj").write_text(
        "\n".join([f"v {x:.3f} {y:.3f} {z:.3f}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f])
    )
    (root / "schedule.csv").write_text(
        "element,date,planned_poc\n"
        "abutment-a,2018-06-22,100\nabutment-b,2018-06-22,60\ndeck,2018-06-22,0\ndeck,2018-07-06,40\n"
    )
    if precedence:
        (root / "precedence.csv").write_text("predecessor,successor\nabutment-a,deck\nabutment-b,deck\n")
    if control:
        (root / "control_points.csv").write_text(
            "design_x,design_y,design_z,scan_x,scan_y,scan_z\n" + "".join(",".join(map(str, r)) + "\n" for r in CONTROL)
        )
    if scans:
        (root / "scans").mkdir()
        # Scan in the scanner's frame: around (1000-1105, 2000-2040) ft, written as LAS in feet.
        pts_ft = np.array([[1_000.0, 2_000.0, 12.0], [1_105.0, 2_040.0, 14.5], [1_050.0, 2_020.0, 13.0]])
        write_las(root / "scans" / "2018-06-22_pass1.las", pts_ft * US_FT, np.zeros(3), scale=US_FT)
        write_las(root / "scans" / "2018-06-22_pass2.laz", (pts_ft + [2.0, 1.0, 0.0]) * US_FT, np.zeros(3), scale=US_FT)
        write_las(root / "scans" / "2018-07-06.las", pts_ft * US_FT, np.zeros(3), scale=US_FT)
    return root


def test_load_project_control_points(tmp_path):
    root = make_project(tmp_path / "bridge")
    project = load_project(root)
    assert project.root == root and project.config.name == "test-bridge"
    assert project.element_names == ["abutment-a", "abutment-b", "deck"]

    # design origin: whole metres at or below the design's minimum corner
    design_min = np.min([lo for lo, _ in [*BOXES.values(), DECK]], axis=0) * US_FT
    np.testing.assert_array_equal(project.design_origin, np.floor(design_min))
    assert project.design_origin.dtype == np.float64
    all_v = np.vstack([e.vertices for e in project.elements])
    assert np.all(all_v.min(axis=0) >= 0) and np.all(all_v.min(axis=0) < 1)
    deck = project.elements[2]
    np.testing.assert_allclose(
        deck.vertices.min(axis=0) + project.design_origin, np.array(DECK[0]) * US_FT, rtol=0, atol=1e-9
    )
    np.testing.assert_allclose(
        deck.vertices.max(axis=0) + project.design_origin, np.array(DECK[1]) * US_FT, rtol=0, atol=1e-9
    )
    for e in project.elements:
        assert e.vertices.dtype == np.float64 and e.faces.dtype == np.int64 and e.faces.shape == (12, 3)
        assert e.source == root / "design" / e.source.name

    # scan origin: rounded mean of the scan-side control points, in metres
    cp = np.array(CONTROL) * US_FT
    np.testing.assert_array_equal(project.scan_origin, np.round(cp[:, 3:].mean(axis=0)))
    np.testing.assert_allclose(project.control_points.design, cp[:, :3] - project.design_origin, rtol=0, atol=1e-9)
    np.testing.assert_allclose(project.control_points.scan, cp[:, 3:] - project.scan_origin, rtol=0, atol=1e-9)

    assert project.precedence == (("abutment-a", "deck"), ("abutment-b", "deck"))
    assert len(project.schedule) == 4
    assert [e.key for e in project.epochs] == ["2018-06-22", "2018-07-06"]
    assert [p.name for p in project.epochs[0].files] == ["2018-06-22_pass1.las", "2018-06-22_pass2.laz"]
    scan = read_epoch(project.epochs[0], project.config.unit_scale, project.scan_origin)
    np.testing.assert_allclose(scan[0], np.array([1000.0, 2000.0, 12.0]) * US_FT - project.scan_origin, atol=1e-6)

    assert project.files == {
        "project.toml": root / "project.toml",
        "design/abutment-a": root / "design" / "abutment-a.stl",
        "design/abutment-b": root / "design" / "abutment-b.stl",
        "design/deck": root / "design" / "deck.obj",
        "schedule": root / "schedule.csv",
        "precedence": root / "precedence.csv",
        "control_points": root / "control_points.csv",
    }


def test_load_project_shared_crs(tmp_path):
    root = make_project(tmp_path / "bridge", coarse="none", precedence=False)
    project = load_project(root)
    np.testing.assert_array_equal(project.scan_origin, project.design_origin)
    assert project.scan_origin is not project.design_origin
    assert project.control_points is None and project.precedence == ()
    assert "precedence" not in project.files and "control_points" not in project.files


def test_load_project_auto(tmp_path):
    root = make_project(tmp_path / "bridge", coarse="auto", control=False)
    project = load_project(root)
    # centre of the first epoch's first file: x 1000-1105 ft, y 2000-2040 ft, z 12-14.5 ft
    centre = np.array([1052.5, 2020.0, 13.25]) * US_FT
    np.testing.assert_array_equal(project.scan_origin, np.round(centre))
    assert project.control_points is None


def test_load_project_metres(tmp_path):
    root = make_project(tmp_path / "bridge", units="m")
    project = load_project(root)
    np.testing.assert_array_equal(project.design_origin, [7_612_339.0, 690_119.0, 250.0])
    assert project.schedule["date"].iloc[0] == dt.date(2018, 6, 22)


def test_missing_root_and_toml(tmp_path):
    with pytest.raises(InputError, match="nowhere: project folder not found"):
        load_project(tmp_path / "nowhere")
    with pytest.raises(InputError, match="project.toml: file not found"):
        load_project(tmp_path)


def test_missing_schedule(tmp_path):
    root = make_project(tmp_path / "bridge")
    (root / "schedule.csv").unlink()
    with pytest.raises(InputError, match="schedule.csv: file not found"):
        load_project(root)


def test_control_points_required(tmp_path):
    root = make_project(tmp_path / "bridge", control=False)
    with pytest.raises(InputError, match="control_points.csv: file not found .*control-points"):
        load_project(root)
    # ... but not for a shared CRS
    (root / "project.toml").write_text('name = "test-bridge"\nunits = "us-ft"\n[registration]\ncoarse = "none"\n')
    assert load_project(root).control_points is None


@pytest.mark.parametrize(
    "breakage, message",
    [
        (lambda r: (r / "design" / "deck.stl").write_bytes(b""), "deck.stl: duplicate element name 'deck'"),
        (
            lambda r: (r / "schedule.csv").open("a").write("wing,2018-06-22,10\n"),
            "schedule.csv: line 6: unknown element 'wing'",
        ),
        (lambda r: (r / "precedence.csv").open("a").write("deck,abutment-a\n"), "precedence.csv: precedence cycle"),
        (
            lambda r: (r / "control_points.csv").write_text(
                "design_x,design_y,design_z,scan_x,scan_y,scan_z\n1,2,3,4,5,6\n"
            ),
            "control_points.csv: needs at least 3",
        ),
        (lambda r: (r / "project.toml").open("a").write("[thresholds]\nmatch = 0\n"), "project.toml: thresholds.match"),
        (lambda r: [p.unlink() for p in (r / "scans").iterdir()], "scans: no scan files"),
        (lambda r: (r / "scans" / "latest.las").write_bytes(b""), "latest.las: cannot tell the scan date"),
        (lambda r: (r / "design" / "deck.obj").write_text("v 0 0 0\n"), "deck.obj: the mesh holds no triangles"),
    ],
)
def test_project_errors(tmp_path, breakage, message):
    root = make_project(tmp_path / "bridge")
    breakage(root)
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(".", r"\.")):
        load_project(root)


def test_project_config_error_type(tmp_path):
    root = make_project(tmp_path / "bridge")
    (root / "project.toml").write_text('name = "test-bridge"\nspeed = 3\n')
    with pytest.raises(ConfigError, match="unknown key 'speed'"):
        load_project(root)
