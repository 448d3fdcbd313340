"""Asset values <-> Arrow tables for the lake: exact (float64 in, float64 out), no Dagster, no geometry.

Each asset of a project has one value type and one codec here (``CODECS``): ``encode(value) -> (table, data)``
and ``decode(table, data) -> value``. Point clouds are float64 columns x, y, z (metres, in the frame named by
the file's ``frame`` data key) plus ``label`` (int32 index into the element names) and ``element`` (the
name, dictionary-encoded); small scalars a reader needs (names, transforms, counts) travel in the file's
key-value data. What a value derives from in the landing area (``sources``: lake path -> sha256) travels with
it, so lineage can name the scan and design files behind every number.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import pandas as pd
import pyarrow as pa

from ..config import ProjectConfig
from ..io.scans import RawPoints
from ..method.coarse import CoarseRegistration
from ..method.registration import Registration
from ..method.transforms import apply
from ..model import ControlPoints, ElementMesh, Segments, VirtualCloud
from ..stages import AsBuiltCloud

# --------------------------------------------------------------------------------------- value types


@dataclasses.dataclass(frozen=True)
class DesignElements:
    """The design: element meshes (metres, design frame) with their files' lake paths and hashes."""

    elements: tuple[ElementMesh, ...]
    design_origin: np.ndarray
    files: tuple[tuple[str, str], ...]  # (lake path, sha256) per element, same order
    sources: dict = dataclasses.field(default_factory=dict)
    design_source: str = ""  # one line: the IFC model read and the map conversion applied (empty for meshes)
    warnings: tuple[str, ...] = ()  # what of the inputs could not be used, one line each

    @property
    def names(self) -> list[str]:
        return [e.name for e in self.elements]


@dataclasses.dataclass(frozen=True)
class Schedule:
    table: pd.DataFrame  # element, date (datetime.date), planned_poc
    sources: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class Precedence:
    pairs: tuple[tuple[str, str], ...]
    sources: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class Settings:
    """What every dated step runs with: the configuration in force (the run's method override applied), both
    frames' origins, the coarse transform (with control-point residuals or the automatic search's figures)."""

    config: ProjectConfig
    coarse: CoarseRegistration
    design_origin: np.ndarray
    scan_origin: np.ndarray
    control_points: ControlPoints | None
    sources: dict = dataclasses.field(default_factory=dict)
    # What every date's result depends on besides its scans (configuration, coarse transform, origins, design
    # files): a date computed under another design key is stale, and the roll-ups leave it out.
    design_key: str = ""

    @property
    def parameters(self) -> dict:
        return self.config.to_dict()


@dataclasses.dataclass(frozen=True)
class StoredVirtualCloud:
    """The virtual cloud and the box of its coarse-aligned points (scan frame), which each date crops around."""

    cloud: VirtualCloud
    scan_box: tuple[np.ndarray, np.ndarray]


@dataclasses.dataclass(frozen=True)
class RegisteredCloud:
    """A date's virtual cloud in the scan frame. Derived state is not stored: the lake file holds only the
    transform; the points are the virtual cloud's, moved when read (``registered``)."""

    transform: np.ndarray  # 4x4 design -> scan


@dataclasses.dataclass(frozen=True)
class DatedTable:
    """A table and the dates it covers (the roll-ups): ``dates`` present, ``dates_missing`` registered but absent."""

    table: pd.DataFrame
    dates: tuple[str, ...] = ()
    dates_missing: tuple[str, ...] = ()
    sources: dict = dataclasses.field(default_factory=dict)
    dates_stale: tuple[str, ...] = ()  # computed under another design or configuration: left out
    versions: dict = dataclasses.field(default_factory=dict)  # date -> the version used (sha256, run, design key)


@dataclasses.dataclass(frozen=True)
class Listing:
    """Files an asset wrote outside the asset folder (name, lake path, sha256), and what they derive from."""

    table: pd.DataFrame
    sources: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class DateRegistration:
    registration: Registration
    row: dict  # the date's registration.csv row (report Table 5.3)


def registered(virtual: VirtualCloud, transform: np.ndarray) -> VirtualCloud:
    """The virtual cloud moved into the scan frame by a date's composite transform (a pure re-expression)."""
    normals = None if virtual.normals is None else virtual.normals @ transform[:3, :3].T
    return VirtualCloud(apply(transform, virtual.points), virtual.labels, virtual.names, normals)


# --------------------------------------------------------------------------------------------- clouds


def _matrix(m) -> list[float]:
    return [float(v) for v in np.asarray(m, dtype=np.float64).ravel()]


def _m4(values) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).reshape(4, 4)


def cloud_table(
    points: np.ndarray, labels: np.ndarray | None = None, names=None, normals: np.ndarray | None = None
) -> pa.Table:
    """Points as float64 x, y, z, labels as int16 with the element name dictionary-encoded beside them,
    normals as float64 nx, ny, nz."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    columns = {c: points[:, k] for k, c in enumerate("xyz")}
    if labels is not None:
        labels = np.asarray(labels, dtype=np.int16)
        columns["label"] = labels
        columns["element"] = pa.DictionaryArray.from_arrays(
            pa.array(labels, pa.int16()), pa.array(list(names), pa.string())
        )
    if normals is not None:
        normals = np.asarray(normals, dtype=np.float64)
        columns.update({"nx": normals[:, 0], "ny": normals[:, 1], "nz": normals[:, 2]})
    return pa.table(columns)


def _xyz(table: pa.Table, names=("x", "y", "z")) -> np.ndarray:
    out = np.empty((table.num_rows, 3), dtype=np.float64)
    for k, name in enumerate(names):
        out[:, k] = table.column(name).to_numpy()
    return out


def _labels(table: pa.Table) -> np.ndarray:
    return table.column("label").to_numpy().astype(np.int32)


def _encode_virtual(value: StoredVirtualCloud):
    v = value.cloud
    table = cloud_table(v.points, v.labels, v.names, v.normals)
    return table, {
        "names": list(v.names),
        "frame": "design",
        "scan_box": [_vec(value.scan_box[0]), _vec(value.scan_box[1])],
    }


def _decode_virtual(table: pa.Table, data: dict) -> StoredVirtualCloud:
    normals = _xyz(table, ("nx", "ny", "nz")) if "nx" in table.column_names else None
    cloud = VirtualCloud(_xyz(table), _labels(table), tuple(data["names"]), normals)
    low, high = (np.asarray(b, dtype=np.float64) for b in data["scan_box"])
    return StoredVirtualCloud(cloud, (low, high))


def _vec(v) -> list[float]:
    return [float(x) for x in np.asarray(v, dtype=np.float64).ravel()]


def _encode_as_built(scan: AsBuiltCloud):
    """A LAS epoch as the files' own integers (int32 X, Y, Z and the pass of each point; per pass the header's
    scales and shift): exact and compact; an epoch with ASCII passes as float64 x, y, z."""
    data = {"date": scan.date, "points_read": int(scan.points_read), "frame": "scan", "units": scan.units}
    raw = scan.raw
    if raw is None:
        return cloud_table(scan.points), data
    table = pa.table({"X": raw.xyz[:, 0], "Y": raw.xyz[:, 1], "Z": raw.xyz[:, 2], "pass": raw.pass_of})
    return table, {**data, "passes": [list(map(list, p)) for p in raw.passes], "unit_scale": raw.unit_scale}


def _decode_as_built(table: pa.Table, data: dict) -> AsBuiltCloud:
    if "X" not in table.column_names:
        return AsBuiltCloud(data["date"], _xyz(table), int(data["points_read"]), units=data.get("units") or {})
    xyz = np.column_stack([table.column(c).to_numpy() for c in "XYZ"]).astype(np.int32, copy=False)
    passes = tuple((tuple(s), tuple(o)) for s, o in data["passes"])
    raw = RawPoints(xyz, table.column("pass").to_numpy().astype(np.uint8), passes, float(data["unit_scale"]))
    return AsBuiltCloud(data["date"], raw.points(), int(data["points_read"]), raw=raw, units=data.get("units") or {})


def _encode_segments(segments: Segments):
    names = segments.names
    return cloud_table(segments.points, segments.labels, names), {"names": list(names), "frame": "scan"}


def _decode_segments(table: pa.Table, data: dict) -> Segments:
    return Segments(_xyz(table), _labels(table), tuple(data["names"]))


def _encode_registered(value: RegisteredCloud):
    return pa.table({"transform": _matrix(value.transform)}), {"frame": "scan", "derived_from": "virtual_cloud"}


def _decode_registered(table: pa.Table, data: dict) -> RegisteredCloud:
    return RegisteredCloud(_m4(table.column("transform").to_numpy()))


# --------------------------------------------------------------------------------------- registration


def _encode_registration(value: DateRegistration):
    r = value.registration
    table = pa.table({"matched_virtual": np.asarray(r.matched_virtual, dtype=np.int64)})
    data = {
        "coarse": _matrix(r.coarse),
        "fine": _matrix(r.fine),
        "rmse": float(r.rmse),
        "points_in": int(r.points_in),
        "points_matched": int(r.points_matched),
        "iterations": int(r.iterations),
        "converged": bool(r.converged),
        "row": value.row,
    }
    return table, data


def _decode_registration(table: pa.Table, d: dict) -> DateRegistration:
    registration = Registration(
        coarse=_m4(d["coarse"]),
        fine=_m4(d["fine"]),
        rmse=float(d["rmse"]),
        points_in=int(d["points_in"]),
        points_matched=int(d["points_matched"]),
        iterations=int(d["iterations"]),
        converged=bool(d["converged"]),
        matched_virtual=table.column("matched_virtual").to_numpy().astype(np.int64),
    )
    return DateRegistration(registration, d["row"])


# ------------------------------------------------------------------------------------ project inputs


def _encode_design(value: DesignElements):
    import trimesh

    columns = {k: [] for k in ("element", "global_id", "file", "sha256", "vertices", "faces", "n_vertices")}
    columns.update({k: [] for k in ("n_triangles", "surface_area_m2", "z_min_m", "z_max_m")})
    for e, (rel, sha) in zip(value.elements, value.files):
        columns["element"].append(e.name)
        columns["global_id"].append(e.global_id)  # the IFC GlobalId (null for meshes)
        columns["file"].append(rel)
        columns["sha256"].append(sha)
        columns["vertices"].append(np.asarray(e.vertices, dtype=np.float64).ravel())
        columns["faces"].append(np.asarray(e.faces, dtype=np.int64).ravel())
        columns["n_vertices"].append(len(e.vertices))
        columns["n_triangles"].append(len(e.faces))
        columns["surface_area_m2"].append(float(trimesh.Trimesh(e.vertices, e.faces, process=False).area))
        columns["z_min_m"].append(float(e.vertices[:, 2].min()))
        columns["z_max_m"].append(float(e.vertices[:, 2].max()))
    columns["global_id"] = pa.array(columns["global_id"], pa.string())
    columns["vertices"] = pa.array(columns["vertices"], pa.list_(pa.float64()))
    columns["faces"] = pa.array(columns["faces"], pa.list_(pa.int64()))
    data = {"design_origin": _vec(value.design_origin), "frame": "design"}
    data.update(design_source=value.design_source, warnings=list(value.warnings))
    return pa.table(columns), data


def _decode_design(table: pa.Table, data: dict) -> DesignElements:
    t = table.to_pydict()
    global_ids = t.get("global_id") or [None] * len(t["element"])
    elements = tuple(
        ElementMesh(
            name,
            np.asarray(v, dtype=np.float64).reshape(-1, 3),
            np.asarray(f, dtype=np.int64).reshape(-1, 3),
            global_id=gid,
        )
        for name, gid, v, f in zip(t["element"], global_ids, t["vertices"], t["faces"])
    )
    files = tuple(zip(t["file"], t["sha256"]))
    return DesignElements(
        elements,
        np.asarray(data["design_origin"], dtype=np.float64),
        files,
        design_source=data.get("design_source", ""),
        warnings=tuple(data.get("warnings", ())),
    )


def _encode_schedule(value: Schedule):
    s = value.table
    table = pa.table(
        {
            "element": pa.array(s["element"].astype(object).tolist(), pa.string()),
            "date": pa.array(list(s["date"]), pa.date32()),
            "planned_poc": pa.array(s["planned_poc"].to_numpy(dtype=np.float64)),
        }
    )
    return table, {}


def _decode_schedule(table: pa.Table, data: dict) -> Schedule:
    frame = pd.DataFrame(
        {
            "element": pd.Series(table.column("element").to_pylist(), dtype=object),
            "date": pd.Series(table.column("date").to_pylist(), dtype=object),
            "planned_poc": pd.Series(table.column("planned_poc").to_numpy(), dtype=np.float64),
        }
    )
    return Schedule(frame)


def _encode_precedence(value: Precedence):
    pairs = value.pairs
    table = pa.table(
        {
            "predecessor": pa.array([a for a, _ in pairs], pa.string()),
            "successor": pa.array([b for _, b in pairs], pa.string()),
        }
    )
    return table, {}


def _decode_precedence(table: pa.Table, data: dict) -> Precedence:
    t = table.to_pydict()
    return Precedence(tuple(zip(t["predecessor"], t["successor"])))


def _encode_settings(value: Settings):
    """One row per control point pair (none when coarse = none or auto); the rest in the file's data."""
    cp, coarse = value.control_points, value.coarse
    n = 0 if cp is None else len(cp.design)
    residuals = np.asarray(coarse.residuals, dtype=np.float64)
    columns = {}
    for prefix, pts in (("design", None if cp is None else cp.design), ("scan", None if cp is None else cp.scan)):
        for k, axis in enumerate("xyz"):
            columns[f"{prefix}_{axis}"] = pa.array([] if pts is None else pts[:, k], pa.float64())
    columns["residual_m"] = pa.array(residuals if len(residuals) == n else np.full(n, np.nan), pa.float64())
    data = {
        "config": value.config.to_dict(),
        "method": value.config.method,
        "coarse_mode": value.config.registration.coarse,
        "coarse_transform": _matrix(coarse.transform),
        "coarse_residuals": residuals.tolist(),
        "control_rmse_m": coarse.rmse if len(residuals) else None,
        "coarse_figures": dict(coarse.figures),
        "design_origin": _vec(value.design_origin),
        "scan_origin": _vec(value.scan_origin),
        "design_key": value.design_key,
    }
    return pa.table(columns), data


def _decode_settings(table: pa.Table, d: dict) -> Settings:
    coarse = CoarseRegistration(
        _m4(d["coarse_transform"]), np.asarray(d["coarse_residuals"], dtype=np.float64), d.get("coarse_figures") or {}
    )
    control = None
    if table.num_rows:
        control = ControlPoints(
            _xyz(table, ("design_x", "design_y", "design_z")), _xyz(table, ("scan_x", "scan_y", "scan_z"))
        )
    origin = (np.asarray(d[k], dtype=np.float64) for k in ("design_origin", "scan_origin"))
    return Settings(ProjectConfig.from_dict(d["config"]), coarse, *origin, control, design_key=d.get("design_key", ""))


# ----------------------------------------------------------------------------------------- tables


def frame_table(df: pd.DataFrame) -> pa.Table:
    return pa.Table.from_pandas(df, preserve_index=False)


def _encode_frame(df: pd.DataFrame):
    return frame_table(df), {}


def _decode_frame(table: pa.Table, data: dict) -> pd.DataFrame:
    return table.to_pandas()


def _encode_dated(value: DatedTable):
    return frame_table(value.table), {
        "dates": list(value.dates),
        "dates_missing": list(value.dates_missing),
        "dates_stale": list(value.dates_stale),
        "versions": value.versions,
    }


def _decode_dated(table: pa.Table, data: dict) -> DatedTable:
    return DatedTable(
        table.to_pandas(),
        tuple(data.get("dates", ())),
        tuple(data.get("dates_missing", ())),
        dates_stale=tuple(data.get("dates_stale", ())),
        versions=data.get("versions", {}),
    )


def _encode_date_clouds(value):
    table = pa.table({"key": list(value.files), "file": list(value.files.values())})
    data = {"images": value.images, "downloads": value.downloads, "notes": list(value.notes)}
    return table, data


def _decode_date_clouds(table: pa.Table, data: dict):
    from ..report import DateClouds

    t = table.to_pydict()
    return DateClouds(dict(zip(t["key"], t["file"])), data["images"], data["downloads"], tuple(data["notes"]))


Encoder = Callable[[object], tuple[pa.Table, dict]]
Decoder = Callable[[pa.Table, dict], object]

CODECS: dict[str, tuple[Encoder, Decoder]] = {
    "design_elements": (_encode_design, _decode_design),
    "schedule": (_encode_schedule, _decode_schedule),
    "precedence": (_encode_precedence, _decode_precedence),
    "registration_settings": (_encode_settings, _decode_settings),
    "virtual_cloud": (_encode_virtual, _decode_virtual),
    "as_built_cloud": (_encode_as_built, _decode_as_built),
    "registration": (_encode_registration, _decode_registration),
    "registered_cloud": (_encode_registered, _decode_registered),
    "segments": (_encode_segments, _decode_segments),
    "raw_poc": (_encode_frame, _decode_frame),
    "labelled_cloud": (_encode_date_clouds, _decode_date_clouds),
    "poc_table": (_encode_dated, _decode_dated),
    "registration_table": (_encode_dated, _decode_dated),
    "progress_report": (_encode_frame, _decode_frame),
    "owner_exports": (lambda v: (frame_table(v.table), {}), lambda t, d: Listing(t.to_pandas())),
}
