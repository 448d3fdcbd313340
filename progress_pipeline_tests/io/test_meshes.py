"""progress_pipeline.io.meshes: STL (binary, ASCII), OBJ, PLY round trips, units, errors."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from progress_pipeline.errors import InputError
from progress_pipeline.io.meshes import list_design, read_element_mesh, write_stl
from progress_pipeline_tests.builders import box_mesh, write_box_stl

LO, HI = (1.0, 2.0, 3.0), (4.0, 6.0, 3.5)


def _area(v, f):
    t = v[f]
    return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum()


def _check_box(mesh, lo=LO, hi=HI, scale=1.0):
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64
    assert mesh.faces.shape == (12, 3) and mesh.vertices.shape == (8, 3)  # STL triangles merged
    np.testing.assert_allclose(mesh.vertices.min(axis=0), np.multiply(lo, scale))
    np.testing.assert_allclose(mesh.vertices.max(axis=0), np.multiply(hi, scale))
    size = (np.subtract(hi, lo)) * scale
    expected = 2 * (size[0] * size[1] + size[1] * size[2] + size[0] * size[2])
    assert _area(mesh.vertices, mesh.faces) == pytest.approx(expected)


def test_box_mesh_is_closed_and_outward():
    v, f = box_mesh(LO, HI)
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(3 * 4 * 0.5)  # positive volume: normals point outward


def test_binary_stl_round_trip(tmp_path):
    path = write_box_stl(tmp_path / "deck.stl", LO, HI)
    assert path.stat().st_size == 84 + 50 * 12
    mesh = read_element_mesh(path, 1.0)
    assert mesh.name == "deck" and mesh.source == path
    _check_box(mesh)


def test_ascii_stl(tmp_path):
    v, f = box_mesh(LO, HI)
    lines = ["solid wing"]
    for tri in v[f]:
        lines += ["facet normal 0 0 0", "outer loop"] + [f"vertex {x:.6f} {y:.6f} {z:.6f}" for x, y, z in tri]
        lines += ["endloop", "endfacet"]
    lines.append("endsolid wing")
    path = tmp_path / "wingwall-n.stl"
    path.write_text("\n".join(lines) + "\n")
    mesh = read_element_mesh(path, 1.0)
    assert mesh.name == "wingwall-n"
    _check_box(mesh)


def test_obj_scene_is_concatenated_and_scaled(tmp_path):
    v1, f1 = box_mesh((0, 0, 0), (1, 1, 1))
    v2, f2 = box_mesh((2, 0, 0), (3, 1, 1))
    text = ["o first"] + [f"v {x} {y} {z}" for x, y, z in v1] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f1]
    text += ["o second"] + [f"v {x} {y} {z}" for x, y, z in v2] + [f"f {a + 9} {b + 9} {c + 9}" for a, b, c in f2]
    path = tmp_path / "parapet.obj"
    path.write_text("\n".join(text) + "\n")
    mesh = read_element_mesh(path, 0.3048)
    assert mesh.faces.shape == (24, 3) and mesh.vertices.shape == (16, 3)
    np.testing.assert_allclose(mesh.vertices.max(axis=0), np.array([3, 1, 1]) * 0.3048)
    assert _area(mesh.vertices, mesh.faces) == pytest.approx(12 * 0.3048**2)


def test_obj_keeps_float64_state_plane_coordinates(tmp_path):
    lo = (7_612_345.123, 690_123.456, 250.789)
    hi = (7_612_355.124, 690_125.457, 251.79)
    v, f = box_mesh(lo, hi)
    path = tmp_path / "abutment.obj"
    path.write_text(
        "\n".join([f"v {x:.3f} {y:.3f} {z:.3f}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f])
    )
    mesh = read_element_mesh(path, 1.0)
    np.testing.assert_allclose(mesh.vertices.min(axis=0), lo, rtol=0, atol=1e-9)
    np.testing.assert_allclose(mesh.vertices.max(axis=0), hi, rtol=0, atol=1e-9)


@pytest.mark.parametrize("encoding", ["binary", "ascii"])
def test_ply(tmp_path, encoding):
    v, f = box_mesh(LO, HI)
    path = tmp_path / "sidewalk.ply"
    path.write_bytes(trimesh.Trimesh(v, f, process=False).export(file_type="ply", encoding=encoding))
    mesh = read_element_mesh(path, 2.0)
    _check_box(mesh, scale=2.0)


def test_write_stl_is_atomic_and_replaces(tmp_path):
    path = tmp_path / "deck.stl"
    write_box_stl(path, (0, 0, 0), (1, 1, 1))
    write_box_stl(path, LO, HI)
    assert [p.name for p in tmp_path.iterdir()] == ["deck.stl"]
    _check_box(read_element_mesh(path, 1.0))
    # Face normals are written outward.
    record = np.frombuffer(path.read_bytes()[84:], dtype=[("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("a", "<u2")])
    centre = (np.array(LO) + np.array(HI)) / 2
    outward = np.einsum("ij,ij->i", record["n"], record["v"].mean(axis=1) - centre)
    assert np.all(outward > 0)


# -------------------------------------------------------------------------------------------- errors


def _truncated_stl(path):
    write_box_stl(path, LO, HI)
    path.write_bytes(path.read_bytes()[:-10])


def _degenerate_stl(path):
    v = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], dtype=float)
    write_stl(path, v, np.array([[0, 1, 2]]))


@pytest.mark.parametrize(
    "name, make, problem",
    [
        ("empty.stl", lambda p: p.write_bytes(b""), "empty mesh file"),
        ("garbage.stl", lambda p: p.write_bytes(bytes(range(256)) * 3), "not an STL file"),
        ("truncated.stl", _truncated_stl, "not an STL file"),
        ("garbage.ply", lambda p: p.write_bytes(b"ply\nformat nonsense\n" + bytes(range(200))), "cannot read mesh"),
        ("points_only.obj", lambda p: p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n"), "no triangles"),
        ("no_faces.stl", lambda p: p.write_bytes(b" " * 80 + b"\x00\x00\x00\x00"), "no triangles"),
        ("nan.obj", lambda p: p.write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n"), "non-finite"),
        ("flat.stl", _degenerate_stl, "zero surface area"),
        ("missing.stl", lambda p: None, "file not found"),
    ],
)
def test_mesh_errors_name_the_file(tmp_path, name, make, problem):
    path = tmp_path / name
    make(path)
    with pytest.raises(InputError) as err:
        read_element_mesh(path, 1.0)
    assert name in str(err.value) and problem in str(err.value), str(err.value)
    assert "\n" not in str(err.value)


def test_list_design(tmp_path):
    design = tmp_path / "design"
    with pytest.raises(InputError, match="design: design folder not found"):
        list_design(design)
    design.mkdir()
    (design / ".DS_Store").write_bytes(b"")
    with pytest.raises(InputError, match="design: no design meshes"):
        list_design(design)
    for name in ("wing.stl", "deck.OBJ", "abutment.ply"):
        (design / name).write_bytes(b"")
    assert [p.name for p in list_design(design)] == ["abutment.ply", "deck.OBJ", "wing.stl"]
    (design / "deck.stl").write_bytes(b"")
    with pytest.raises(InputError, match=r"deck.stl: duplicate element name 'deck' \(also deck.OBJ\)"):
        list_design(design)
    (design / "deck.stl").unlink()
    (design / "model.ifc").write_bytes(b"")
    with pytest.raises(InputError, match="model.ifc: unsupported design file"):
        list_design(design)
