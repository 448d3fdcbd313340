"""An IFC design model (design/<anything>.ifc, IFC2X3 / IFC4 / IFC4X3) read into element meshes with IfcOpenShell.

Elements are the physical products with a body representation: IfcElement and its subclasses (walls, slabs,
beams, columns, footings, piles, bearings, railings, courses, proxies, ...), not spatial structure, openings and
other feature elements, virtual elements or terrain. Each is tessellated in the model's engineering coordinates,
converted to metres from the file's length unit. The elements stay in the model's own (engineering) axes, so the
method sees the design as the designer drew it; the model's IfcMapConversion (IFC4+; IfcMapConversionScaled in
IFC4.3, the ePSet_MapConversion convention in IFC2X3) or IfcRigidOperation to a projected CRS is returned as the
rigid engineering -> CRS transform (its scale factors, if any, applied to the vertices), which ``coarse = "none"``
uses as the coarse registration: a georeferenced model and scans in that CRS need no control points.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model import DesignSource, ElementMesh

SCHEMAS = ("IFC2X3", "IFC4", "IFC4X3")
# Products that are IfcElements but not built work the scans can see.
NOT_BUILT = ("IfcFeatureElement", "IfcVirtualElement", "IfcGeographicElement")
BODY_IDENTIFIERS = ("Body", "Facetation")
_UNSAFE = re.compile(r"[\x00-\x1f\x7f/\\]")


@dataclass(frozen=True)
class IfcDesign:
    """The elements of an IFC model in metres, engineering axes (not origin-subtracted); ``source.to_world``
    places them in the projected CRS; what could not be used (one line each)."""

    elements: tuple[ElementMesh, ...]
    source: DesignSource
    model: object  # the open ifcopenshell.file (its work schedule is read from it)
    element_of: dict[int, str]  # IFC entity id of a product -> element name
    warnings: tuple[str, ...]


def _clean(text: str | None) -> str:
    return _UNSAFE.sub("_", " ".join(str(text or "").split()))


def element_names(products) -> dict[int, str]:
    """entity id -> name: its Name where unique among ``products``, else Name-GlobalId; IfcType-GlobalId
    when it has no Name (names are kept as written, bar control characters and path separators)."""
    names = {p.id(): _clean(p.Name) for p in products}
    counts = Counter(names.values())
    out = {}
    for p in products:
        name = names[p.id()]
        out[p.id()] = (
            f"{p.is_a()}-{p.GlobalId}" if not name else (name if counts[name] == 1 else f"{name}-{p.GlobalId}")
        )
    return out


def _has_body(product) -> bool:
    rep = getattr(product, "Representation", None)
    if rep is None:
        return False
    return any(r.RepresentationIdentifier in BODY_IDENTIFIERS for r in rep.Representations)


def _listing(items: list[str], limit: int = 5) -> str:
    shown = ", ".join(items[:limit])
    return shown + (f", ... (+{len(items) - limit} more)" if len(items) > limit else "")


def open_ifc(path: Path):
    """The open model; a file IfcOpenShell cannot parse or of another schema is an InputError."""
    import ifcopenshell

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    if path.stat().st_size == 0:
        raise InputError(path, "empty IFC file")
    try:
        model = ifcopenshell.open(str(path))
    except Exception as err:  # IfcOpenShell raises its own error types, or RuntimeError, on bad files
        text = " ".join(str(err).split()) or type(err).__name__
        if "schema" in text.lower():
            raise InputError(path, f"unsupported IFC schema ({text}); expected one of {', '.join(SCHEMAS)}") from None
        raise InputError(path, f"cannot read IFC: {text}") from None
    if model.schema not in SCHEMAS:
        raise InputError(path, f"unsupported IFC schema {model.schema}; expected one of {', '.join(SCHEMAS)}")
    return model


def read_ifc_design(path: Path, coarse: str = "control-points") -> IfcDesign:
    """Every element with a body, tessellated, in metres of the model's engineering axes (map scale applied)."""
    import ifcopenshell.geom
    import ifcopenshell.util.unit
    import trimesh  # here, not at import: a date run reads no design file (io.meshes)

    path = Path(path)
    model = open_ifc(path)
    warnings: list[str] = []
    products = [p for p in model.by_type("IfcElement") if not any(p.is_a(t) for t in NOT_BUILT)]
    # An assembly whose parts are elements themselves is measured through its parts.
    parts = {o.id() for p in products for rel in getattr(p, "IsDecomposedBy", ()) or () for o in rel.RelatedObjects}
    products = [p for p in products if not (any(o.id() in parts for r in p.IsDecomposedBy for o in r.RelatedObjects))]
    bodiless = [p for p in products if not _has_body(p)]
    products = [p for p in products if _has_body(p)]
    if bodiless:
        names = element_names(bodiless)
        warnings.append(
            f"{path}: {len(bodiless)} element(s) without body geometry left out: "
            + _listing([names[p.id()] for p in bodiless])
        )
    if not products:
        raise InputError(path, "no element with body geometry (IfcElement with a 'Body' representation)")

    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)  # placements applied: the model's engineering coordinates, metres
    shapes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    # CGAL first (a tessellated body in 0.1 s where OpenCascade takes 2 s), OpenCascade for what CGAL cannot do
    iterator = ifcopenshell.geom.iterator(
        settings, model, 2, include=products, geometry_library="hybrid-cgal-simple-opencascade"
    )
    if iterator.initialize():
        while True:
            shape = iterator.get()
            verts = np.asarray(shape.geometry.verts, dtype=np.float64).reshape(-1, 3)
            faces = np.asarray(shape.geometry.faces, dtype=np.int64).reshape(-1, 3)
            shapes[shape.id] = (verts, faces)
            if not iterator.next():
                break

    to_world, scale, source = _placement(model, path, coarse, warnings)
    names = element_names(products)
    elements, element_of, failed = [], {}, []
    for p in products:
        verts, faces = shapes.get(p.id(), (np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)))
        if not len(faces) or not np.all(np.isfinite(verts)) or _area(verts, faces) <= 0:
            failed.append(names[p.id()])
            continue
        merged = trimesh.Trimesh(vertices=verts * scale, faces=faces, process=True, validate=False)
        elements.append(
            ElementMesh(
                name=names[p.id()],
                vertices=np.ascontiguousarray(merged.vertices, dtype=np.float64),
                faces=np.ascontiguousarray(merged.faces, dtype=np.int64),
                source=path,
                global_id=p.GlobalId,
            )
        )
        element_of[p.id()] = names[p.id()]
    if failed:
        warnings.append(f"{path}: {len(failed)} element(s) whose body gave no surface left out: {_listing(failed)}")
    if not elements:
        raise InputError(path, "no element's body geometry could be tessellated")
    elements.sort(key=lambda e: e.name)
    source = DesignSource(
        kind="ifc",
        path=path,
        schema=model.schema_identifier,
        length_unit_m=float(ifcopenshell.util.unit.calculate_unit_scale(model)),
        conversion=source[0],
        target_crs=source[1],
        to_world=to_world,
        scale=tuple(float(v) for v in scale),
        project_global_id=next((p.GlobalId for p in model.by_type("IfcProject")), ""),
    )
    return IfcDesign(tuple(elements), source, model, element_of, tuple(warnings))


def _area(verts: np.ndarray, faces: np.ndarray) -> float:
    tri = verts[faces]
    return float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())


def _placement(model, path: Path, coarse: str, warnings: list[str]) -> tuple[np.ndarray, np.ndarray, tuple[str, str]]:
    """The model's coordinate operation as (rigid 4x4 engineering -> projected-CRS metres, the (3,) scale along
    the engineering axes applied before it, (its kind, the target CRS name)). Without one, identity. A rigid operation to a geographic CRS (degrees) cannot place the
    model in the scans' CRS: a warning, or an error when ``coarse = "none"`` relies on it."""
    import ifcopenshell.util.geolocation as geo
    import ifcopenshell.util.unit as units

    operations = [] if model.schema == "IFC2X3" else list(model.by_type("IfcCoordinateOperation"))
    operation = operations[0] if operations else None
    crs = getattr(operation, "TargetCRS", None)
    crs_name = str(getattr(crs, "Name", "") or "")
    if (
        operation is not None
        and operation.is_a("IfcRigidOperation")
        and crs is not None
        and crs.is_a("IfcGeographicCRS")
    ):
        problem = (
            f"its IfcRigidOperation places the model in the geographic CRS {crs_name or '(unnamed)'} (degrees), "
            "not a projected CRS scans can share"
        )
        if coarse == "none":
            raise InputError(path, problem + '; use registration.coarse = "control-points" or "auto"')
        warnings.append(f"{path}: {problem}; the model's engineering coordinates are used")
        return np.eye(4), np.ones(3), ("none", "")
    helmert = geo.get_helmert_transformation_parameters(model)
    if helmert is None:
        return np.eye(4), np.ones(3), ("none", "")
    project_unit = float(units.calculate_unit_scale(model))  # file length unit -> metres
    map_unit = project_unit  # the CRS's MapUnit; absent, the project's length unit
    if crs is not None and getattr(crs, "MapUnit", None) is not None:
        map_unit = float(units.get_named_unit_scale(crs.MapUnit))
    theta = math.atan2(helmert.xao, helmert.xaa)
    c, s = math.cos(theta), math.sin(theta)
    k = map_unit * helmert.scale / project_unit  # engineering metres -> CRS metres
    scale = k * np.array([helmert.factor_x, helmert.factor_y, helmert.factor_z], dtype=np.float64)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    T[:3, 3] = map_unit * np.array([helmert.e, helmert.n, helmert.h], dtype=np.float64)
    if not (np.all(np.isfinite(T)) and np.all(np.isfinite(scale)) and np.all(scale > 0)):
        raise InputError(path, "its map conversion is degenerate (zero, negative or non-finite scale)")
    kind = operation.is_a() if operation is not None else "ePSet_MapConversion"
    if model.schema == "IFC2X3":
        crs_name = ""
    return T, scale, (kind, crs_name)
