"""Files for CAD/GIS tools: the labelled as-built cloud (LAS/LAZ) and the design meshes coloured by status (PLY/GLB).

Labelled cloud (``write_labelled_las``), LAS 1.4 point format 6, readable by CloudCompare, Potree's converter,
PDAL, QGIS:

* ``classification`` = 64 + element index (ASPRS reserves 64-255 for user classes), 1 ("unclassified") for
  points on no element. Only 192 user classes exist: elements from index 191 on all get class 255, and
  ``element_id`` is the authoritative label.
* extra dimensions ``element_id`` (int32, element index, -1 = none) and ``distance_to_design`` (float32,
  metres, distance to the nearest design point, see ``report.labels``).
* the class -> element names in the standard "Classification Lookup" VLR (LASF_Spec, record 0; names cut to
  15 characters as the format demands) and in full in a sidecar ``<name>.classes.json``.
* coordinates in the project's units (``scale`` = metres per project unit), georeferenced like the input
  scans (``origin`` added back), so the file overlays the original scans and the CRS they are in.

Status meshes (``write_status_meshes``): every element's design mesh, moved into the scan frame by the
date's registration when a ``transform`` is given, coloured by status (not started grey, in progress amber,
complete green, occluded blue; ``report.status``):

* ``.ply``: binary, **double** vertex coordinates (float32 would lose decimetres at state-plane magnitudes),
  per-vertex and per-face RGBA and a per-face ``element`` index; CloudCompare, MeshLab, Blender.
* ``.glb``: one named node per element, vertex colours; glTF stores float32, so coordinates are relative to
  ``origin`` (recorded in the sidecar and the scene's extras); for web viewers and PowerPoint 3D.
Either way the sidecar ``<name>.elements.json`` lists element, index, status and colour.
"""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import laspy
import numpy as np

from ..io._atomic import atomic_output
from ..io.scans import write_las
from ..method.transforms import apply
from ..model import NOT_STARTED, ElementMesh
from .status import STATUS_COLOURS, status_rgba

CLASS_BASE = 64  # first ASPRS user-definable class
CLASS_UNLABELLED = 1  # ASPRS "unclassified"
CLASS_MAX = 255


def element_classes(labels: np.ndarray) -> np.ndarray:
    """LAS classification (uint8) for element labels (-1 = none)."""
    labels = np.asarray(labels, dtype=np.int64)
    return np.where(labels >= 0, np.minimum(CLASS_BASE + labels, CLASS_MAX), CLASS_UNLABELLED).astype(np.uint8)


def class_table(names: Sequence[str]) -> dict[int, str]:
    """classification -> description, as written to the VLR and the sidecar."""
    table = {CLASS_UNLABELLED: "not on an element"}
    for i, name in enumerate(names):
        c = min(CLASS_BASE + i, CLASS_MAX)
        table[c] = name if c not in table else f"{table[c]} | {name}"
    return table


def _classification_lookup_vlr(table: Mapping[int, str]) -> laspy.VLR:
    """LAS 1.4 R15 'Classification Lookup': 256 records of (uint8 class, char[15] description)."""
    data = bytearray()
    for c in range(256):
        desc = table.get(c, "").encode("ascii", "replace")[:15]
        data += bytes([c]) + desc.ljust(15, b"\0")
    return laspy.VLR(user_id="LASF_Spec", record_id=0, description="Classification Lookup", record_data=bytes(data))


def _sidecar(path: Path, kind: str) -> Path:
    return path.with_name(f"{path.name.split('.')[0]}.{kind}.json")


def _write_json(path: Path, data: dict) -> Path:
    with atomic_output(path) as f:
        f.write((json.dumps(data, indent=2, sort_keys=False) + "\n").encode())
    return path


def write_labelled_las(
    path: Path,
    points: np.ndarray,
    origin: np.ndarray,
    labels: np.ndarray,
    names: Sequence[str],
    distance: np.ndarray,
    scale: float = 1.0,
    date: str | None = None,
) -> Path:
    """Write the as-built cloud (metres relative to ``origin`` metres, the scan frame) with its element labels and
    distance to design; LAZ when ``path`` ends in .laz. Returns ``path``; the sidecar sits next to it."""
    path = Path(path)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    labels = np.asarray(labels, dtype=np.int64).reshape(-1)
    distance = np.asarray(distance, dtype=np.float64).reshape(-1)
    if not (len(labels) == len(distance) == len(points)):
        raise ValueError(f"{len(points)} points, {len(labels)} labels, {len(distance)} distances")
    if len(labels) and (labels.min() < -1 or labels.max() >= len(names)):
        raise ValueError("labels must be -1 or index the element names")
    distance32 = np.where(np.isfinite(distance), distance, -1.0).astype(np.float32)  # -1: farther than measured
    table = class_table(names)
    write_las(
        path,
        points,
        origin,
        scale=scale,
        classification=element_classes(labels),
        extra={"element_id": labels.astype(np.int32), "distance_to_design": distance32},
        # the scan date, not today, so the same input gives the same bytes
        creation_date=dt.date.fromisoformat(str(date)[:10]) if date else dt.date(2000, 1, 1),
        vlrs=[_classification_lookup_vlr(table)],
    )
    counts = np.bincount(labels + 1, minlength=len(names) + 1)
    _write_json(
        _sidecar(path, "classes"),
        {
            "file": path.name,
            "scan_date": date,
            "units": "project units (metres x 1/scale)",
            "metres_per_unit": scale,
            "origin_m": [float(v) for v in np.asarray(origin, dtype=np.float64).reshape(3)],
            "classification": {str(c): d for c, d in sorted(table.items())},
            "element_id": {str(i): n for i, n in enumerate(names)} | {"-1": "not on an element"},
            "points_per_element": {n: int(counts[i + 1]) for i, n in enumerate(names)}
            | {"not on an element": int(counts[0])},
            "distance_to_design": "metres to the nearest design point (sampled surfaces); -1 if farther than 1 m",
        },
    )
    return path


# ----------------------------------------------------------------------------------------------- meshes


def _ply_bytes(
    vertices: np.ndarray,
    faces: np.ndarray,
    vertex_rgba: np.ndarray,
    face_rgba: np.ndarray,
    face_element: np.ndarray,
    comments,
) -> bytes:
    header = ["ply", "format binary_little_endian 1.0"]
    header += [f"comment {c}" for c in comments]
    header += [
        f"element vertex {len(vertices)}",
        "property double x", "property double y", "property double z",
        "property uchar red", "property uchar green", "property uchar blue", "property uchar alpha",
        f"element face {len(faces)}",
        "property list uchar int vertex_indices",
        "property uchar red", "property uchar green", "property uchar blue", "property uchar alpha",
        "property int element",
        "end_header",
    ]  # fmt: skip
    vdt = np.dtype([("xyz", "<f8", (3,)), ("rgba", "u1", (4,))])
    v = np.empty(len(vertices), dtype=vdt)
    v["xyz"], v["rgba"] = vertices, vertex_rgba
    fdt = np.dtype([("n", "u1"), ("idx", "<i4", (3,)), ("rgba", "u1", (4,)), ("element", "<i4")])
    f = np.empty(len(faces), dtype=fdt)
    f["n"], f["idx"], f["rgba"], f["element"] = 3, faces, face_rgba, face_element
    return ("\n".join(header) + "\n").encode("ascii") + v.tobytes() + f.tobytes()


def write_status_meshes(
    path: Path,
    elements: Sequence[ElementMesh],
    status: Mapping[str, str],
    origin: np.ndarray,
    transform: np.ndarray | None = None,
    scale: float = 1.0,
    date: str | None = None,
) -> Path:
    """Write every element's mesh coloured by its status as one .ply (default) or .glb.

    Vertices (metres, design frame) are moved by ``transform`` (design -> scan, e.g. the date's
    ``Registration.transform``) when given; ``origin`` (metres) is the origin of the frame they end up in
    (``project.scan_origin`` with a transform, ``project.design_origin`` without). PLY coordinates are
    (p + origin) / scale, in project units; GLB coordinates are p / scale, relative to the origin."""
    path = Path(path)
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    T = np.eye(4) if transform is None else np.asarray(transform, dtype=np.float64)
    parts, listing = [], []
    for index, element in enumerate(elements):
        s = status.get(element.name, NOT_STARTED)
        rgba = np.array(status_rgba(s), dtype=np.uint8)
        parts.append((element, apply(T, np.asarray(element.vertices, dtype=np.float64)), rgba))
        listing.append(
            {"index": index, "element": element.name, "status": s, "colour": STATUS_COLOURS.get(s, "#424242")}
        )
    suffix = path.suffix.lower()
    if suffix == ".ply":
        offsets = np.cumsum([0] + [len(v) for _, v, _ in parts])
        vertices = np.vstack([v for _, v, _ in parts]) if parts else np.empty((0, 3))
        faces = (
            np.vstack([np.asarray(e.faces, np.int64) + offsets[i] for i, (e, _, _) in enumerate(parts)])
            if parts
            else np.empty((0, 3), np.int64)
        )
        vertex_rgba = np.vstack([np.tile(c, (len(v), 1)) for _, v, c in parts]) if parts else np.empty((0, 4), np.uint8)
        face_rgba = (
            np.vstack([np.tile(c, (len(e.faces), 1)) for e, _, c in parts]) if parts else np.empty((0, 4), np.uint8)
        )
        face_element = (
            np.concatenate([np.full(len(e.faces), i, np.int32) for i, (e, _, _) in enumerate(parts)])
            if parts
            else np.empty(0, np.int32)
        )
        comments = [
            "progress_pipeline design meshes coloured by status",
            f"scan_date {date or '-'}",
            "face property element = index in " + _sidecar(path, "elements").name,
        ]
        data = _ply_bytes((vertices + origin) / scale, faces, vertex_rgba, face_rgba, face_element, comments)
        with atomic_output(path) as f:
            f.write(data)
    elif suffix in (".glb", ".gltf"):
        import trimesh

        scene = trimesh.Scene()
        for element, v, c in parts:
            mesh = trimesh.Trimesh(vertices=v / scale, faces=np.asarray(element.faces, np.int64), process=False)
            mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=np.tile(c, (len(v), 1)))
            scene.add_geometry(mesh, node_name=element.name, geom_name=element.name)
        scene.metadata["origin"] = [float(x) / scale for x in origin]
        scene.metadata["scan_date"] = date
        data = scene.export(file_type="glb")
        with atomic_output(path.with_suffix(".glb")) as f:
            f.write(data)
        path = path.with_suffix(".glb")
    else:
        raise ValueError(f"unsupported mesh format {path.suffix!r}; use .ply or .glb")
    _write_json(
        _sidecar(path, "elements"),
        {
            "file": path.name,
            "scan_date": date,
            "metres_per_unit": scale,
            "origin_m": [float(x) for x in origin],
            "coordinates": "absolute (origin added)" if suffix == ".ply" else "relative to origin",
            "elements": listing,
            "colours": STATUS_COLOURS,
        },
    )
    return path
