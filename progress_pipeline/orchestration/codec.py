"""Model objects <-> Arrow tables for the lake: exact (float64 in, float64 out), no Dagster, no geometry.

Point clouds are float64 columns x, y, z (metres, in the frame named by the file's ``frame`` data key)
plus ``label`` (int32 index into the element names) and ``element`` (the name, dictionary-encoded);
small scalars a reader needs (names, transforms, counts) travel in the file's key-value data.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from ..config import ProjectConfig
from ..io.lake import StoredAsset
from ..method.coarse import CoarseRegistration
from ..method.registration import Registration
from ..model import ControlPoints, ElementMesh, Project, Segments, VirtualCloud
from ..stages import AsBuiltCloud

# ------------------------------------------------------------------------------------------- config


def config_to_dict(config: ProjectConfig) -> dict:
    return dataclasses.asdict(config)


def _from_dict(cls, data: dict):
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        value = data[f.name]
        kind = hints.get(f.name)
        if dataclasses.is_dataclass(kind) and isinstance(value, dict):
            value = _from_dict(kind, value)
        kwargs[f.name] = value
    return cls(**kwargs)


def config_from_dict(data: dict) -> ProjectConfig:
    """The inverse of config_to_dict (no re-validation: the values were validated when project.toml was read)."""
    return _from_dict(ProjectConfig, data)


# --------------------------------------------------------------------------------------------- clouds


def cloud_table(
    points: np.ndarray, labels: np.ndarray | None = None, names=None, normals: np.ndarray | None = None
) -> pa.Table:
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2]}
    if labels is not None:
        labels = np.asarray(labels, dtype=np.int32)
        columns["label"] = labels
        columns["element"] = pa.DictionaryArray.from_arrays(
            pa.array(labels, pa.int32()), pa.array(list(names), pa.string())
        )
    if normals is not None:
        normals = np.asarray(normals, dtype=np.float64)
        columns.update({"nx": normals[:, 0], "ny": normals[:, 1], "nz": normals[:, 2]})
    return pa.table(columns)


def _xyz(table: pa.Table, prefix: str = "") -> np.ndarray:
    cols = [f"{prefix}x", f"{prefix}y", f"{prefix}z"] if prefix else ["x", "y", "z"]
    out = np.empty((table.num_rows, 3), dtype=np.float64)
    for k, name in enumerate(cols):
        out[:, k] = table.column(name).to_numpy()
    return out


def virtual_cloud_table(virtual: VirtualCloud) -> tuple[pa.Table, dict]:
    table = cloud_table(virtual.points, virtual.labels, virtual.names, virtual.normals)
    return table, {"names": list(virtual.names), "frame": "design"}


def virtual_cloud_from(stored: StoredAsset) -> VirtualCloud:
    t = stored.table
    normals = None
    if "nx" in t.column_names:
        normals = np.column_stack([t.column(c).to_numpy() for c in ("nx", "ny", "nz")]).astype(np.float64)
    return VirtualCloud(_xyz(t), t.column("label").to_numpy().astype(np.int32), tuple(stored.data["names"]), normals)


def as_built_table(scan: AsBuiltCloud) -> tuple[pa.Table, dict]:
    return cloud_table(scan.points), {"date": scan.date, "points_read": int(scan.points_read), "frame": "scan"}


def as_built_from(stored: StoredAsset) -> AsBuiltCloud:
    return AsBuiltCloud(stored.data["date"], _xyz(stored.table), int(stored.data["points_read"]))


def segments_table(segments: Segments, names) -> tuple[pa.Table, dict]:
    return cloud_table(segments.points, segments.labels, names), {"names": list(names), "frame": "scan"}


def segments_from(stored: StoredAsset) -> Segments:
    return Segments(_xyz(stored.table), stored.table.column("label").to_numpy().astype(np.int32))


def registered_cloud(virtual: VirtualCloud, registration: Registration) -> VirtualCloud:
    """The virtual cloud moved into the scan frame by the date's composite transform (a pure re-expression)."""
    from ..method.transforms import apply

    t = registration.transform
    normals = None if virtual.normals is None else virtual.normals @ t[:3, :3].T
    return VirtualCloud(apply(t, virtual.points), virtual.labels, virtual.names, normals)


# --------------------------------------------------------------------------------------- registration


def _matrix(m) -> list[float]:
    return [float(v) for v in np.asarray(m, dtype=np.float64).ravel()]


def registration_table(registration: Registration, row: dict) -> tuple[pa.Table, dict]:
    table = pa.table({"matched_virtual": np.asarray(registration.matched_virtual, dtype=np.int64)})
    data = {
        "coarse": _matrix(registration.coarse),
        "fine": _matrix(registration.fine),
        "rmse": float(registration.rmse),
        "points_in": int(registration.points_in),
        "points_matched": int(registration.points_matched),
        "iterations": int(registration.iterations),
        "converged": bool(registration.converged),
        "row": row,  # the registration.csv row of the date (report Table 5.3)
    }
    return table, data


def registration_from(stored: StoredAsset) -> Registration:
    d = stored.data
    return Registration(
        coarse=np.asarray(d["coarse"], dtype=np.float64).reshape(4, 4),
        fine=np.asarray(d["fine"], dtype=np.float64).reshape(4, 4),
        rmse=float(d["rmse"]),
        points_in=int(d["points_in"]),
        points_matched=int(d["points_matched"]),
        iterations=int(d["iterations"]),
        converged=bool(d["converged"]),
        matched_virtual=stored.table.column("matched_virtual").to_numpy().astype(np.int64),
    )


# ------------------------------------------------------------------------------------ project inputs


def design_elements_table(project: Project, file_of) -> tuple[pa.Table, dict]:
    """One row per element: name, IFC GlobalId (null for meshes), source file and its sha256 (``file_of(path) ->
    (rel, sha256)``), the mesh (flattened vertices and faces, metres relative to the design origin), counts,
    surface area, z range."""
    import trimesh

    rows = {
        k: []
        for k in (
            "element",
            "global_id",
            "file",
            "sha256",
            "vertices",
            "faces",
            "n_vertices",
            "n_triangles",
            "surface_area_m2",
            "z_min_m",
            "z_max_m",
        )
    }
    for e in project.elements:
        rel, sha = file_of(e.source)
        rows["element"].append(e.name)
        rows["global_id"].append(e.global_id)
        rows["file"].append(rel)
        rows["sha256"].append(sha)
        rows["vertices"].append(np.asarray(e.vertices, dtype=np.float64).ravel())
        rows["faces"].append(np.asarray(e.faces, dtype=np.int64).ravel())
        rows["n_vertices"].append(len(e.vertices))
        rows["n_triangles"].append(len(e.faces))
        rows["surface_area_m2"].append(float(trimesh.Trimesh(e.vertices, e.faces, process=False).area))
        rows["z_min_m"].append(float(e.vertices[:, 2].min()))
        rows["z_max_m"].append(float(e.vertices[:, 2].max()))
    table = pa.table(
        {
            "element": rows["element"],
            "global_id": pa.array(rows["global_id"], pa.string()),
            **{k: rows[k] for k in ("file", "sha256")},
            "vertices": pa.array(rows["vertices"], pa.list_(pa.float64())),
            "faces": pa.array(rows["faces"], pa.list_(pa.int64())),
            **{k: rows[k] for k in ("n_vertices", "n_triangles", "surface_area_m2", "z_min_m", "z_max_m")},
        }
    )
    source = project.design_source.describe() if project.design_source is not None else ""
    return table, {
        "design_origin": _matrix(project.design_origin),
        "frame": "design",
        "design_source": source,  # where an IFC model was placed (its map conversion)
        "warnings": list(project.warnings),  # inputs that could not be used, one line each
    }


def design_elements_from(stored: StoredAsset, lake_root: Path) -> tuple[ElementMesh, ...]:
    t = stored.table.to_pydict()
    out = []
    global_ids = t.get("global_id") or [None] * len(t["element"])
    for name, gid, rel, v, f in zip(t["element"], global_ids, t["file"], t["vertices"], t["faces"]):
        out.append(
            ElementMesh(
                name,
                np.asarray(v, dtype=np.float64).reshape(-1, 3),
                np.asarray(f, dtype=np.int64).reshape(-1, 3),
                lake_root / rel,
                gid,
            )
        )
    return tuple(out)


def schedule_table(schedule: pd.DataFrame) -> pa.Table:
    return pa.table(
        {
            "element": pa.array(schedule["element"].astype(object).tolist(), pa.string()),
            "date": pa.array(list(schedule["date"]), pa.date32()),
            "planned_poc": pa.array(schedule["planned_poc"].to_numpy(dtype=np.float64)),
        }
    )


def schedule_from(stored: StoredAsset) -> pd.DataFrame:
    t = stored.table
    return pd.DataFrame(
        {
            "element": pd.Series(t.column("element").to_pylist(), dtype=object),
            "date": pd.Series(t.column("date").to_pylist(), dtype=object),
            "planned_poc": pd.Series(t.column("planned_poc").to_numpy(), dtype=np.float64),
        }
    )


def precedence_table(precedence) -> pa.Table:
    return pa.table(
        {
            "predecessor": pa.array([a for a, _ in precedence], pa.string()),
            "successor": pa.array([b for _, b in precedence], pa.string()),
        }
    )


def precedence_from(stored: StoredAsset) -> tuple[tuple[str, str], ...]:
    t = stored.table.to_pydict()
    return tuple(zip(t["predecessor"], t["successor"]))


def settings_table(project: Project, config: ProjectConfig, coarse: CoarseRegistration) -> tuple[pa.Table, dict]:
    """Registration settings: the configuration in force, both frames' origins, the coarse transform and
    per-control-point residuals (one row per control point pair; no rows when coarse = none)."""
    cp = project.control_points
    n = 0 if cp is None else len(cp.design)
    residuals = np.asarray(coarse.residuals, dtype=np.float64)
    columns = {}
    for prefix, pts in (("design", None if cp is None else cp.design), ("scan", None if cp is None else cp.scan)):
        for k, axis in enumerate("xyz"):
            columns[f"{prefix}_{axis}"] = pa.array([] if pts is None else pts[:, k], pa.float64())
    columns["residual_m"] = pa.array(residuals if len(residuals) == n else np.full(n, np.nan), pa.float64())
    data = {
        "config": config_to_dict(config),
        "method": config.method,
        "coarse_mode": config.registration.coarse,
        "coarse_transform": _matrix(coarse.transform),
        "coarse_residuals": residuals.tolist(),
        "control_rmse_m": coarse.rmse if len(residuals) else None,
        "coarse_figures": dict(coarse.figures),
        "design_origin": _matrix(project.design_origin),
        "scan_origin": _matrix(project.scan_origin),
    }
    return pa.table(columns), data


@dataclasses.dataclass(frozen=True)
class Settings:
    config: ProjectConfig
    coarse: CoarseRegistration
    design_origin: np.ndarray
    scan_origin: np.ndarray
    control_points: ControlPoints | None


def settings_from(stored: StoredAsset) -> Settings:
    d, t = stored.data, stored.table
    coarse = CoarseRegistration(
        np.asarray(d["coarse_transform"], dtype=np.float64).reshape(4, 4),
        np.asarray(d["coarse_residuals"], dtype=np.float64),
        d.get("coarse_figures") or {},
    )
    control = None
    if t.num_rows:
        design = np.column_stack([t.column(f"design_{a}").to_numpy() for a in "xyz"]).astype(np.float64)
        scan = np.column_stack([t.column(f"scan_{a}").to_numpy() for a in "xyz"]).astype(np.float64)
        control = ControlPoints(design, scan)
    return Settings(
        config_from_dict(d["config"]),
        coarse,
        np.asarray(d["design_origin"], dtype=np.float64),
        np.asarray(d["scan_origin"], dtype=np.float64),
        control,
    )


def project_view(
    landing: Path,
    settings: Settings,
    elements: tuple[ElementMesh, ...] = (),
    schedule: pd.DataFrame | None = None,
    precedence: tuple[tuple[str, str], ...] = (),
    epochs=(),
) -> Project:
    """A model.Project assembled from stored assets (the parts a stage needs; the rest left empty)."""
    if schedule is None:
        schedule = pd.DataFrame(
            {
                "element": pd.Series([], dtype=object),
                "date": pd.Series([], dtype=object),
                "planned_poc": pd.Series([], dtype=np.float64),
            }
        )
    return Project(
        root=landing,
        config=settings.config,
        elements=tuple(elements),
        schedule=schedule,
        precedence=tuple(precedence),
        control_points=settings.control_points,
        epochs=tuple(epochs),
        design_origin=settings.design_origin,
        scan_origin=settings.scan_origin,
    )


def frame_table(df: pd.DataFrame) -> pa.Table:
    return pa.Table.from_pandas(df, preserve_index=False)
