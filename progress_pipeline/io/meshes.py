"""Design meshes: one file per element (STL binary/ASCII, OBJ, PLY), file stem = element name."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model import ElementMesh
from ._atomic import atomic_output
from .scans import is_ignored

MESH_SUFFIXES = (".stl", ".obj", ".ply")


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text or type(err).__name__


def list_design(design_dir: Path) -> list[Path]:
    """Mesh files of ``design_dir``, sorted by name; one element per file stem."""
    design_dir = Path(design_dir)
    if not design_dir.is_dir():
        raise InputError(design_dir, "design folder not found")
    found: dict[str, Path] = {}
    for path in sorted(design_dir.iterdir()):
        if is_ignored(path):  # hidden files, unfinished uploads, our own temp files
            continue
        if path.is_dir():
            raise InputError(path, "unexpected folder; design meshes must sit directly in design/")
        if path.suffix.lower() not in MESH_SUFFIXES:
            raise InputError(path, f"unsupported design file; expected one of {', '.join(MESH_SUFFIXES)} (or one .ifc)")
        if path.stem in found:
            raise InputError(path, f"duplicate element name '{path.stem}' (also {found[path.stem].name})")
        found[path.stem] = path
    if not found:
        raise InputError(design_dir, f"no design meshes ({'|'.join(MESH_SUFFIXES)})")
    return sorted(found.values(), key=lambda p: p.name)


def read_element_mesh(path: Path, scale: float) -> ElementMesh:
    """One element's mesh in metres (vertices * ``scale``; not origin-subtracted), float64 / int64."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    if path.stat().st_size == 0:
        raise InputError(path, "empty mesh file")
    if path.suffix.lower() == ".stl":
        _check_stl(path)
    import trimesh  # here, not at import: ~1 CPU s with networkx, which a run that reads no mesh file never pays

    try:
        # force="mesh" concatenates OBJ/PLY scenes (several objects) into one mesh; process=False keeps
        # the raw vertices so that non-finite values are reported, not silently dropped.
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as err:  # trimesh raises anything from ValueError to IndexError on bad files
        raise InputError(path, f"cannot read mesh: {_one_line(err)}") from None
    faces = np.asarray(getattr(mesh, "faces", np.empty((0, 3))), dtype=np.int64).reshape(-1, 3)
    vertices = np.asarray(getattr(mesh, "vertices", np.empty((0, 3))), dtype=np.float64).reshape(-1, 3)
    if len(faces) == 0:
        raise InputError(path, "the mesh holds no triangles")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(path, "the mesh has faces that index missing vertices")
    if not np.all(np.isfinite(vertices)):
        raise InputError(path, "the mesh has non-finite vertex coordinates")
    vertices = vertices * float(scale)
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    if not area > 0:
        raise InputError(path, "the mesh has zero surface area")
    # STL stores three vertices per triangle; merge them so the mesh is indexed like OBJ/PLY.
    merged = trimesh.Trimesh(vertices=vertices, faces=faces, process=True, validate=False)
    return ElementMesh(
        name=path.stem,
        vertices=np.ascontiguousarray(merged.vertices, dtype=np.float64),
        faces=np.ascontiguousarray(merged.faces, dtype=np.int64),
        source=path,
    )


def _check_stl(path: Path) -> None:
    """Tell garbage from STL up front: trimesh would read it as an empty ASCII STL."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(84)
    if len(head) == 84 and 84 + 50 * int.from_bytes(head[80:84], "little") == size:
        return  # binary STL (its 80-byte header may even start with "solid")
    if head.lstrip()[:5].lower() == b"solid":
        return  # ASCII STL
    raise InputError(
        path, "not an STL file: neither binary (size does not match the triangle count) nor ASCII ('solid ...')"
    )


def write_stl(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Binary STL (float32, as the format demands) written atomically."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
    record = np.zeros(len(f), dtype=[("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])
    record["normal"] = normals
    record["vertices"] = tri
    header = b"progress_pipeline binary STL".ljust(80, b" ")
    with atomic_output(Path(path)) as out:
        out.write(header)
        out.write(np.uint32(len(f)).tobytes())
        out.write(record.tobytes())
