"""The data lake (SPEC "Data lake"): landing area, asset files (Parquet with key-value metadata), lineage table.

Layout under the lake root (``$PROGRESS_PIPELINE_LAKE``, default ``./data_lake``)::

    landing/<project>/                       project folders as delivered (input contract); never modified here
    assets/<project>/<asset>.parquet         unpartitioned assets
    assets/<project>/<asset>/<date>.parquet  assets partitioned by scan date (ISO date)
    lineage/<time>_<run>_<project>_<asset>[_<date>]_<id>.parquet   one small file = one row per materialization

Every file is written atomically (temp file + os.replace), so nothing stored is ever half-written, and the
temp names are hidden (".*.tmp"), which pyarrow's dataset reader skips: ``pd.read_parquet(<lake>/lineage)``
always reads complete rows. No Dagster in here: the orchestration layer reaches this class only through
its ``LakeResource``, so another backend (object storage) can replace the local folder later.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import filecmp
import hashlib
import json
import os
import re
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import InputError, PipelineError
from ._atomic import atomic_output
from ._links import link_or_clone
from .scans import is_ignored

LAKE_ENV = "PROGRESS_PIPELINE_LAKE"
DEFAULT_LAKE = "data_lake"
LANDING = "landing"
ASSETS = "assets"
REPORTS = "reports"
LINEAGE = "lineage"

# Parquet key-value metadata: provenance (what produced the file) and stage data (what a reader needs).
PROVENANCE_KEY = b"progress_pipeline.provenance"
DATA_KEY = b"progress_pipeline.data"

# The input contract of a project folder: only these are registered into the landing area.
PROJECT_FILES = (
    "project.toml",
    "schedule.csv",
    "precedence.csv",
    "control_points.csv",
    "schedule.xer",
    "schedule.xml",
    "task_elements.csv",
)
PROJECT_DIRS = ("design", "scans")

_NAME_RE = re.compile(r"^[a-z0-9-]+$")
_SPLIT_COLUMNS = frozenset(("x", "y", "z", "nx", "ny", "nz", "X", "Y", "Z"))
_CHUNK = 1 << 22

LINEAGE_SCHEMA = pa.schema(
    [
        ("asset_key", pa.string()),  # Dagster asset key, "/"-joined (e.g. truax_creek/poc_table)
        ("project", pa.string()),
        ("asset", pa.string()),
        ("partition", pa.string()),  # scan date, null for unpartitioned assets
        ("run_id", pa.string()),
        ("code_version", pa.string()),
        ("parameters", pa.string()),  # JSON: the project configuration the step ran with (method, thresholds, ...)
        ("input_files", pa.list_(pa.string())),  # files read by this step, relative to the lake root
        ("input_hashes", pa.list_(pa.string())),  # sha256 of each, same order
        ("source_files", pa.list_(pa.string())),  # landing files this output derives from, transitively
        ("source_hashes", pa.list_(pa.string())),
        ("upstream_code_versions", pa.list_(pa.string())),  # code versions of every step upstream (and this one)
        ("output_file", pa.string()),
        ("output_hash", pa.string()),
        ("output_rows", pa.int64()),
        ("materialized_at", pa.timestamp("us", tz="UTC")),
    ]
)


class MissingInLake(PipelineError):
    """An asset file the step needs has not been materialized (yet) in the lake."""


def default_lake_root(given: str | Path | None = None) -> Path:
    """``given`` if set, else ``$PROGRESS_PIPELINE_LAKE``, else ``./data_lake``."""
    return Path(given or os.environ.get(LAKE_ENV) or DEFAULT_LAKE)


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _json_default(v: Any):
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (Path, dt.date, dt.datetime)):
        return str(v)
    raise TypeError(f"not JSON serializable: {type(v).__name__}")


def to_json(value: Any) -> str:
    """JSON that round-trips float64 exactly (repr), numpy scalars/arrays and NaN/inf included."""
    return json.dumps(value, default=_json_default)


@dataclass(frozen=True)
class StoredAsset:
    """One asset file read back: its table, its key-value metadata and where/what it was."""

    rel: str  # path relative to the lake root
    sha256: str
    table: pa.Table
    provenance: dict
    data: dict

    def to_pandas(self) -> pd.DataFrame:
        return self.table.to_pandas()


@dataclass(frozen=True)
class Written:
    rel: str
    sha256: str
    rows: int


@dataclass
class Provenance:
    """What a step read (inputs) and, transitively, which landing files and code it derives from."""

    inputs: dict[str, str] = field(default_factory=dict)  # rel -> sha256
    sources: dict[str, str] = field(default_factory=dict)  # landing rel -> sha256
    code_versions: set[str] = field(default_factory=set)

    def add_input(self, stored: StoredAsset) -> None:
        self.inputs[stored.rel] = stored.sha256
        self.sources.update(stored.provenance.get("sources", {}))
        self.code_versions.update(stored.provenance.get("code_versions", []))

    def add_source(self, rel: str, sha256: str) -> None:
        self.inputs[rel] = sha256
        self.sources[rel] = sha256


class Lake:
    """The lake on a local folder. Paths are owned here; callers name assets, projects and partitions."""

    def __init__(self, root: Path | str):
        self.root = Path(root)

    # ------------------------------------------------------------------------------------------ paths

    def abspath(self, rel: str) -> Path:
        return self.root / rel

    def relpath(self, path: Path) -> str:
        path = Path(path)
        try:
            return path.resolve().relative_to(self.root.resolve()).as_posix()
        except ValueError:
            return str(path)

    def landing_dir(self, project: str) -> Path:
        return self.root / LANDING / project

    def report_dir(self, project: str) -> Path:
        """Where the progress report (pictures, HTML pages) of a project is written: <lake>/reports/<project>/."""
        return self.root / REPORTS / project

    def scans_dir(self, project: str) -> Path:
        return self.landing_dir(project) / "scans"

    def asset_rel(self, project: str, asset: str, partition: str | None = None) -> str:
        if partition is None:
            return f"{ASSETS}/{project}/{asset}.parquet"
        return f"{ASSETS}/{project}/{asset}/{partition}.parquet"

    @property
    def lineage_dir(self) -> Path:
        return self.root / LINEAGE

    # ---------------------------------------------------------------------------------------- landing

    def landing_projects(self) -> list[str]:
        """Folders of landing/ that look like projects: a valid name and a project.toml."""
        base = self.root / LANDING
        if not base.is_dir():
            return []
        return sorted(
            p.name for p in base.iterdir() if p.is_dir() and _NAME_RE.match(p.name) and (p / "project.toml").is_file()
        )

    def hash_source(self, path: Path) -> tuple[str, str]:
        """(rel, sha256) of a landing file, for lineage."""
        return self.relpath(path), self.sha256(path)

    def sha256(self, path: Path) -> str:
        """The file's sha256, remembered in the lake (``.cache/sha256.json``) by what identifies its content
        without reading it: size, mtime, inode and ctime (which only the kernel sets, on any change). A scan
        is read once to be hashed, not on every run that uses it."""
        path = Path(path)
        st = path.stat()
        key = f"{path.resolve()}"
        ident = [st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns]
        cache = self._hash_cache()
        if cache.get(key, (None,))[:4] == ident:
            return cache[key][4]
        digest = sha256_file(path)
        cache[key] = [*ident, digest]
        self._save_hash_cache()
        return digest

    _HASHES = ".cache/sha256.json"

    def _hash_cache(self) -> dict:
        if getattr(self, "_hashes", None) is None:
            try:
                self._hashes = json.loads((self.root / self._HASHES).read_text())
            except (FileNotFoundError, ValueError):
                self._hashes = {}
        return self._hashes

    def _save_hash_cache(self) -> None:
        # A cache: losing an entry costs one more read, nothing else.
        with contextlib.suppress(OSError), atomic_output(self.root / self._HASHES) as f:
            f.write(json.dumps(self._hashes).encode())

    def read_provenance(self, rel: str) -> dict | None:
        """An asset file's provenance from its Parquet footer alone (None when the file is not there)."""
        try:
            meta = pq.read_schema(self.abspath(rel)).metadata or {}
        except (FileNotFoundError, OSError, pa.ArrowInvalid):
            return None
        return json.loads(meta.get(PROVENANCE_KEY, b"{}"))

    def register_project(self, source: Path, name: str) -> list[str]:
        """Put a project folder's input-contract files into landing/<name>/; return the files added.

        Each file lands as a hard link where source and lake share a file system (no bytes copied), else as
        a reflink or a copy (``_links.link_or_clone``). Landing files are never modified: a file already in
        the landing copy with the same name and the same bytes is skipped; one with different bytes is refused
        (InputError naming it) before anything lands. Files only in the landing copy (e.g. scans uploaded there
        directly) stay: landing only grows.
        """
        source = Path(source)
        dest_root = self.landing_dir(name)
        pairs: list[tuple[Path, Path]] = []
        for rel in contract_files(source):
            src, dest = source / rel, dest_root / rel
            if dest.exists():
                if not dest.is_file() or not _same_content(src, dest):
                    raise InputError(
                        src,
                        f"differs from {dest}, already in the lake's landing area; landing files are never modified"
                        " (give the new file another name, or use another project name or --lake)",
                    )
                continue
            pairs.append((src, dest))
        added = []
        for src, dest in pairs:
            link_or_clone(src, dest)
            added.append(dest.relative_to(dest_root).as_posix())
        return added

    # ----------------------------------------------------------------------------------------- assets

    def has_asset(self, rel: str) -> bool:
        return self.abspath(rel).is_file()

    def asset_partitions(self, project: str, asset: str) -> list[str]:
        folder = self.root / ASSETS / project / asset
        if not folder.is_dir():
            return []
        return sorted(p.stem for p in folder.glob("*.parquet") if not p.name.startswith("."))

    def write_asset(self, rel: str, table: pa.Table, provenance: dict, data: dict | None = None) -> Written:
        meta = dict(table.schema.metadata or {})
        meta[PROVENANCE_KEY] = to_json(provenance).encode()
        meta[DATA_KEY] = to_json(data or {}).encode()
        table = table.replace_schema_metadata(meta)
        sink = pa.BufferOutputStream()
        # Coordinates and normals (fixed-width numbers in spatially coherent order) compress best split by
        # byte (measured on a 2.3 M-point virtual cloud: 1.4 MB against 13 MB with dictionaries).
        split = [c for c in table.column_names if c in _SPLIT_COLUMNS]
        pq.write_table(
            table,
            sink,
            compression="zstd",
            use_dictionary=[c for c in table.column_names if c not in _SPLIT_COLUMNS],
            use_byte_stream_split=split or False,
        )
        buf = sink.getvalue()
        digest = hashlib.sha256(memoryview(buf)).hexdigest()
        with atomic_output(self.abspath(rel)) as f:
            f.write(memoryview(buf))
        return Written(rel, digest, table.num_rows)

    def file_key(self, rel: str) -> tuple:
        """What identifies a file's current content without reading it (path, size, mtime, inode): a file
        rewritten (atomically, by rename) gets a new inode."""
        try:
            st = self.abspath(rel).stat()
        except FileNotFoundError:
            raise MissingInLake(rel, "not in the lake yet (materialize that asset first)") from None
        return (str(self.abspath(rel)), st.st_size, st.st_mtime_ns, st.st_ino)

    def read_asset(self, rel: str, sha256: str | None = None) -> StoredAsset:
        """An asset file, its table and key-value metadata; ``sha256`` when the caller already knows it (it
        wrote the file), else computed from the bytes read."""
        path = self.abspath(rel)
        try:
            raw = path.read_bytes()
        except FileNotFoundError:
            raise MissingInLake(rel, "not in the lake yet (materialize that asset first)") from None
        table = pq.read_table(pa.BufferReader(raw))
        meta = table.schema.metadata or {}
        provenance = json.loads(meta.get(PROVENANCE_KEY, b"{}"))
        data = json.loads(meta.get(DATA_KEY, b"{}"))
        return StoredAsset(rel, sha256 or hashlib.sha256(raw).hexdigest(), table, provenance, data)

    # ---------------------------------------------------------------------------------------- lineage

    def append_lineage(self, row: dict) -> Path:
        """Write one lineage row as its own small Parquet file (append-safe: no file is ever rewritten)."""
        row = dict(row)
        when = row.setdefault("materialized_at", dt.datetime.now(dt.timezone.utc))
        for name in LINEAGE_SCHEMA.names:
            row.setdefault(name, None)
        table = pa.Table.from_pylist([row], schema=LINEAGE_SCHEMA)
        part = f"_{row['partition']}" if row.get("partition") else ""
        name = f"{when:%Y%m%dT%H%M%S%f}Z_{(row.get('run_id') or 'norun')[:8]}_{row['project']}_{row['asset']}{part}_{uuid.uuid4().hex[:8]}.parquet"
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink)
        path = self.lineage_dir / name
        with atomic_output(path) as f:
            f.write(memoryview(sink.getvalue()))
        return path

    def read_lineage(self) -> pd.DataFrame:
        """All lineage rows (what ``pd.read_parquet("<lake>/lineage")`` gives), oldest first."""
        if not self.lineage_dir.is_dir() or not any(self.lineage_dir.glob("*.parquet")):
            return LINEAGE_SCHEMA.empty_table().to_pandas()
        return pd.read_parquet(self.lineage_dir).sort_values("materialized_at", kind="stable").reset_index(drop=True)


def contract_files(source: Path) -> list[str]:
    """Relative paths of the input-contract files of a project folder (hidden/partial files left out)."""
    out = [name for name in PROJECT_FILES if (source / name).is_file()]
    for folder in PROJECT_DIRS:
        d = source / folder
        if d.is_dir():
            out += [f"{folder}/{p.name}" for p in sorted(d.iterdir()) if p.is_file() and not is_ignored(p)]
    return out


def _same_content(a: Path, b: Path) -> bool:
    if os.path.samefile(a, b):  # the landing file is a hard link to the source
        return True
    return filecmp.cmp(a, b, shallow=False)  # reads each once, stops at the first difference
