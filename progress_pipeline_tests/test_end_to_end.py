"""End to end: a small project folder (box elements, a noisy misaligned scan, control points) through the CLI."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from progress_pipeline.cli import main
from progress_pipeline.io.scans import write_las
from progress_pipeline.method.sampling import sample_triangles
from progress_pipeline.method.transforms import apply, from_rotation_translation

from .helpers import box_mesh, write_box_stl

# Design frame (local). Deck on two abutments; a parapet along one edge.
ELEMENTS = {
    "Abutment_S": ((0.0, 0.0, 0.0), (1.5, 10.0, 4.0)),
    "Abutment_N": ((18.5, 0.0, 0.0), (20.0, 10.0, 4.0)),
    "Deck": ((0.0, 0.0, 4.0), (20.0, 10.0, 4.5)),
    "Parapet_W": ((0.0, 9.5, 4.5), (20.0, 10.0, 5.5)),
}
# Scan frame: state-plane-like metres, rotated 25 degrees.
GEOREF = from_rotation_translation(Rotation.from_euler("z", 25, degrees=True).as_matrix(), [2_345_678.0, 456_789.0, 70.0])
DRIFT = from_rotation_translation(Rotation.from_euler("zyx", [0.05, 0.01, -0.01], degrees=True).as_matrix(), [0.02, -0.015, 0.01])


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
    (root / "project.toml").write_text('name = "tiny-bridge"\nunits = "m"\n[registration]\ncoarse = "control-points"\n[sampling]\nspacing = 0.06\n')
    schedule = ["element,date,planned_poc"]
    for name in ELEMENTS:
        schedule += [f"{name},2018-07-01,{50 if name == 'Deck' else (0 if name == 'Parapet_W' else 100)}", f"{name},2018-07-15,{0 if name == 'Parapet_W' else 100}"]
    (root / "schedule.csv").write_text("\n".join(schedule) + "\n" + extra_schedule_row)
    (root / "precedence.csv").write_text("predecessor,successor\nAbutment_S,Deck\nAbutment_N,Deck\nDeck,Parapet_W\n")
    corners = np.array([[0, 0, 4.5], [20, 0, 4.5], [20, 10, 4.5], [0, 10, 4.5], [0, 0, 0]], float)
    picked = apply(GEOREF, corners) + np.random.default_rng(5).normal(0, 0.005, corners.shape)
    rows = ["design_x,design_y,design_z,scan_x,scan_y,scan_z"] + [",".join(f"{v:.4f}" for v in [*d, *s]) for d, s in zip(corners, picked)]
    (root / "control_points.csv").write_text("\n".join(rows) + "\n")
    rng = np.random.default_rng(11)
    for i, date in enumerate(["2018-07-01", "2018-07-15"]):
        pts = scan_points(date, rng)
        half = len(pts) // 2
        # two passes per date, one LAS and one LAZ; the file origin is a rounded georeferenced corner
        write_las(root / "scans" / f"{date}_pass1.las", pts[:half] - GEOREF[:3, 3], GEOREF[:3, 3])
        write_las(root / "scans" / f"{date}_pass2.laz", pts[half:] - GEOREF[:3, 3], GEOREF[:3, 3])
    return root


def read_csv(path: Path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = make_project(tmp_path_factory.mktemp("project") / "tiny")
    out = tmp_path_factory.mktemp("export")
    assert main(["run", str(root), "--export", str(out), "--method", "spr811"]) == 0
    return root, out


def test_poc_csv_has_contract_columns_and_known_answers(exported):
    _, out = exported
    rows = read_csv(out / "poc.csv")
    assert list(rows[0])[:7] == ["element", "scan_date", "poc", "poc_raw", "planned_poc", "difference", "detected"]
    by = {(r["element"], r["scan_date"]): r for r in rows}
    assert len(rows) == 8
    assert abs(float(by["Deck", "2018-07-01"]["poc"]) - 50) <= 5  # half the deck built along its length
    assert float(by["Deck", "2018-07-15"]["poc"]) >= 95
    for abutment in ("Abutment_S", "Abutment_N"):
        assert float(by[abutment, "2018-07-01"]["poc"]) >= 95
    assert by["Parapet_W", "2018-07-15"]["detected"] == "false" and by["Parapet_W", "2018-07-15"]["poc_raw"] == ""
    assert float(by["Parapet_W", "2018-07-15"]["poc"]) == 0
    deck = by["Deck", "2018-07-01"]
    assert float(deck["difference"]) == pytest.approx(float(deck["poc"]) - float(deck["planned_poc"]))


def test_registration_csv_reports_matches_and_rmse(exported):
    _, out = exported
    rows = read_csv(out / "registration.csv")
    assert [r["scan_date"] for r in rows] == ["2018-07-01", "2018-07-15"]
    assert list(rows[0])[:4] == ["scan_date", "points_in", "points_matched", "rmse_m"]
    for r in rows:
        assert int(r["points_matched"]) > 0.5 * int(r["points_near_design"]) > 0
        assert int(r["points_in"]) > 150_000  # every point of both passes was read (before cropping)
        assert float(r["rmse_m"]) < 0.05


def test_schedule_naming_unknown_element_fails_with_one_line(tmp_path, capsys):
    root = make_project(tmp_path / "bad", extra_schedule_row="Pier_9,2018-07-01,10\n")
    assert main(["run", str(root)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "schedule.csv" in err and "Pier_9" in err


def test_scan_far_from_design_fails_without_a_table(tmp_path, capsys):
    root = make_project(tmp_path / "far")
    for f in (root / "scans").iterdir():
        f.unlink()
    write_las(root / "scans" / "2018-07-01.las", np.random.default_rng(0).uniform(0, 10, (5000, 3)), GEOREF[:3, 3] + [9000.0, 0, 0])
    out = tmp_path / "out"
    assert main(["run", str(root), "--export", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "2018-07-01.las" in err and len(err.splitlines()) == 1
    assert not (out / "poc.csv").exists()


@pytest.mark.parametrize("method", ["spr811", "coverage"])
def test_scan_with_nothing_built_fails_registration_loudly(tmp_path, capsys, method):
    """Only bare ground near the design (nothing within 7 cm of any design face): the date fails, no table."""
    root = make_project(tmp_path / "bare")
    for f in (root / "scans").iterdir():
        f.unlink()
    rng = np.random.default_rng(2)
    ground = np.column_stack([rng.uniform(-5, 25, 40000), rng.uniform(-5, 15, 40000), np.full(40000, -0.6)])
    write_las(root / "scans" / "2018-07-01.las", apply(GEOREF, ground) - GEOREF[:3, 3], GEOREF[:3, 3])
    out = tmp_path / "out"
    assert main(["run", str(root), "--export", str(out), "--method", method, "--lake", str(tmp_path / "lake")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "2018-07-01" in err, err
    assert not (out / "poc.csv").exists()
