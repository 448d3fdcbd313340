"""The data lake (SPEC "Data lake"): landing area, asset files (Parquet with key-value metadata), lineage table.

Layout under the lake root (``$PROGRESS_PIPELINE_LAKE``, default ``./data_lake``; a folder, or an S3 prefix
``s3://BUCKET/PREFIX``)::

    landing/<project>/                       project folders as delivered (input contract); never modified here
    assets/<project>/<asset>.parquet         unpartitioned assets
    assets/<project>/<asset>/<date>.parquet  assets partitioned by scan date (ISO date)
    archive/<project>/<asset>[/<date>]/<sha256>.parquet   every version of the result assets (history): a
                                             reflink or copy of the file as written (small files), its own inode
    lineage/<time>_<run>_<project>_<asset>[_<date>]_<id>.parquet   one small file = one row per materialization
    lineage/_<project>.head                  the newest lineage file of the project and its sha256: each
                                             lineage file names its predecessor's hash (a chain), so an edit
                                             to any of them is found (``verify``)
    landing/<project>/withdrawn/<time>/      scans taken out of scans/ by ``withdraw`` (kept, in lineage)
    locks/<project>.lock                     who writes the project now (``io/locks.py``)

Every path operation goes through one filesystem layer (``storage.Storage``: fsspec's local file system or
s3fs), so a local and an S3 lake run the same code, with the same paths, hashes, provenance and lineage.
Every file is written atomically (locally temp file + os.replace, the temp names hidden (".*.tmp"), which
pyarrow's dataset reader skips; on S3 one PUT), so nothing stored is ever half-written:
``pd.read_parquet(<lake>/lineage)`` always reads complete rows. Files that readers need on disk (scans,
meshes, the report's folder) are the lake's own locally and a cache's copy from S3 (``Lake.fetch_landing``,
``Lake.epochs``, ``Lake.report_folder``). No Dagster in here: the orchestration layer reaches this class only
through its ``LakeResource``.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import hashlib
import json
import os
import re
import uuid
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import InputError, LakeError, PipelineError
from ..model import ScanEpoch
from ._atomic import atomic_output, reap_stale_temps
from .locks import LocalLock, ProjectLock, holding
from .scans import ScanListing, group_epochs, is_ignored, scan_listing
from .storage import Stat, Storage, is_url, sha256_file

LAKE_ENV = "PROGRESS_PIPELINE_LAKE"
DEFAULT_LAKE = "data_lake"
LANDING = "landing"
ASSETS = "assets"
REPORTS = "reports"
LINEAGE = "lineage"
HASH_CACHE = ".cache/sha256.json"  # Lake.sha256's memory of file hashes (verify checks the entries in force)
ARCHIVE = "archive"
LOCKS = "locks"
WITHDRAWN = "withdrawn"  # landing/<project>/withdrawn/<time>/<file>
WITHDRAWN_ASSET = "withdrawn"  # the lineage rows of withdrawals
UNREAD_ASSET = "unread"  # the lineage rows of landing files no step reads (a README.md among the scans)
UI_PICTURES = "dagster"  # reports/<project>/dagster/: the poc_table roll-up's pictures as the UI shows them

# Parquet key-value metadata: provenance (what produced the file) and stage data (what a reader needs).
PROVENANCE_KEY = b"progress_pipeline.provenance"
DATA_KEY = b"progress_pipeline.data"
PREVIOUS_KEY = b"progress_pipeline.previous"  # a lineage file's predecessor(s) in its project's chain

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
LINEAGE_LOCK_WAIT_S = 300.0  # a writer waits this long for another's lineage append (each holds it < 1 s)
_ASSET_RE = re.compile(r"^[a-z][a-z0-9_]*$")
_PARTITION_RE = re.compile(r"^\d{4}-\d{2}-\d{2}$")
_LINEAGE_NAME_RE = re.compile(r"^\d{8}T\d{12}Z_[^_]*_(?P<project>[a-z0-9-]+)_(?P<rest>.+)_[0-9a-f]{8}\.parquet$")
_SPLIT_COLUMNS = frozenset(("x", "y", "z", "nx", "ny", "nz", "X", "Y", "Z"))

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
        ("version_file", pa.string()),  # where this version of the output stays once replaced (archive/), or null
    ]
)


class MissingInLake(PipelineError):
    """An asset file the step needs has not been materialized (yet) in the lake."""


class TamperedInLake(LakeError):
    """A lake file's bytes differ from the sha256 its lineage records."""


def default_lake_root(given: str | Path | None = None) -> str | Path:
    """``given`` if set, else ``$PROGRESS_PIPELINE_LAKE``, else ``./data_lake``: a folder (Path) or an
    ``s3://BUCKET/PREFIX`` URL (kept as the string)."""
    location = given or os.environ.get(LAKE_ENV) or DEFAULT_LAKE
    return str(location) if is_url(location) else Path(location)


def check_name(project: str) -> str:
    if not isinstance(project, str) or not _NAME_RE.match(project):
        raise LakeError(repr(project), "not a project name ([a-z0-9-]+)")
    return project


def check_partition(partition: str) -> str:
    """A partition key is a scan date (YYYY-MM-DD), checked before any path is built from it: a key such as
    ``../../x`` (which a Dagster UI user can add) never reaches the file system."""
    try:
        if not isinstance(partition, str) or not _PARTITION_RE.match(partition):
            raise ValueError
        dt.date.fromisoformat(partition)
    except ValueError:
        raise LakeError(repr(partition), "not a scan date partition (YYYY-MM-DD)") from None
    return partition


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
    """The lake on a local folder or an S3 prefix. Paths are owned here; callers name assets, projects and
    partitions. ``location`` is the folder or URL; ``root`` the local folder holding its files' bytes (the lake
    itself, or for S3 the cache: what ``landing_dir``, ``scans_dir`` and ``report_dir`` are under)."""

    def __init__(self, root: Path | str):
        self.storage = Storage(root)
        self.location = self.storage.url
        self.root = self.storage.local_root

    # ------------------------------------------------------------------------------------------ paths

    def abspath(self, rel: str) -> Path:
        """Where ``rel``'s bytes are on disk (for S3: in the cache, once fetched)."""
        return self.storage.local_path(rel)

    def uri(self, rel: str) -> str:
        """``rel`` as a person finds it: a local path, or s3://bucket/prefix/rel."""
        return self.storage.uri(rel)

    def relpath(self, path: Path) -> str:
        rel = self.storage.rel_of(Path(path))
        return rel if rel is not None else str(path)

    def landing_dir(self, project: str) -> Path:
        return self.root / LANDING / project

    def report_dir(self, project: str) -> Path:
        """Where the progress report (pictures, HTML pages) of a project is: <lake>/reports/<project>/ (for S3 its
        cache copy; write through ``report_folder``)."""
        return self.root / REPORTS / project

    def scans_dir(self, project: str) -> Path:
        return self.landing_dir(project) / "scans"

    def asset_rel(self, project: str, asset: str, partition: str | None = None) -> str:
        check_name(project)
        if not _ASSET_RE.match(asset):
            raise LakeError(repr(asset), "not an asset name")
        if partition is None:
            return f"{ASSETS}/{project}/{asset}.parquet"
        return f"{ASSETS}/{project}/{asset}/{check_partition(partition)}.parquet"

    def version_rel(self, project: str, asset: str, partition: str | None, sha256: str) -> str:
        """Where a version of an asset file is kept (content-addressed): ``archive/<project>/<asset>[/<date>]/``."""
        folder = self.asset_rel(project, asset, partition).removeprefix(f"{ASSETS}/").removesuffix(".parquet")
        return f"{ARCHIVE}/{folder}/{sha256}.parquet"

    @property
    def lineage_dir(self) -> Path:
        return self.root / LINEAGE

    # ------------------------------------------------------------------------------------------ locks

    def lock(self, project: str) -> ProjectLock:
        """The project's lock (``io/locks.py``): ``with holding(lake.lock(p)):`` around a whole-project write.
        A file lock under ``root``: for an S3 lake that is this machine's cache folder, so it orders the writers
        of one machine only (object storage has no lock; writers on several machines rely on Dagster's run
        queue and pools)."""
        return LocalLock(self.root / LOCKS / f"{check_name(project)}.lock", f"project {project} in lake {self.root}")

    def _lineage_lock(self, project: str) -> ProjectLock:
        return LocalLock(self.root / LOCKS / f"{project}.lineage.lock", f"lineage of {project} in lake {self.root}")

    def verify(self, project: str | None = None) -> list:
        """Every file of the lake (of one project) re-hashed against its lineage: the mismatches
        (``io/verify.py``; ``progress-pipeline verify`` prints them). A local lake only (not done for S3)."""
        from .verify import verify

        self._local_only("verify")
        return verify(self, project)

    def reap_stale_temps(self, project: str | None = None) -> list[Path]:
        """Remove temp files left by writers that were killed (``_atomic.reap_stale_temps``: only those whose
        writer process is gone, so a live writer's, holding the lock or not, is never touched); of one project
        (its landing, assets, archive and report folders, its lineage files, the hash cache) or of the whole
        lake. Every entry point that writes to a lake calls it: ``run``, a Dagster run (the IO manager), the
        upload sensor. An S3 lake has none: an object appears whole or not at all."""
        if not self.storage.is_local:
            return []
        if project is None:
            folders = [self.root / d for d in (LANDING, ASSETS, ARCHIVE, REPORTS, LINEAGE, Path(HASH_CACHE).parent)]
            return [p for d in folders for p in reap_stale_temps(d)]
        check_name(project)
        folders = [self.root / d / project for d in (LANDING, ASSETS, ARCHIVE, REPORTS)]
        removed = [p for d in folders for p in reap_stale_temps(d)]
        # lineage/ and .cache/ are shared by the projects: there, this project's lineage files and head, and
        # the hash cache (every project's writers keep it)
        removed += reap_stale_temps(self.lineage_dir, lambda target: _lineage_of(target) == project)
        removed += reap_stale_temps((self.root / HASH_CACHE).parent, lambda target: target == Path(HASH_CACHE).name)
        return removed

    def _local_only(self, what: str) -> None:
        if not self.storage.is_local:
            raise LakeError(self.location, f"{what} works on a local lake only (not done for S3 yet)")

    # ---------------------------------------------------------------------------------------- landing

    def landing_projects(self) -> list[str]:
        """Folders of landing/ that look like projects: a valid name and a project.toml."""
        return [
            name
            for name in self.storage.list_dirs(LANDING)
            if _NAME_RE.match(name) and self.storage.exists(f"{LANDING}/{name}/project.toml")
        ]

    def project_files(self, project: str) -> dict[str, Stat]:
        """The input-contract files of a landing project but its scans (project.toml, design/, the CSVs and
        schedules): rel within the project -> Stat."""
        base = f"{LANDING}/{project}"
        out = {name: st for name, st in self.storage.list(base).items() if name in PROJECT_FILES}
        for folder in PROJECT_DIRS:
            if folder != "scans":
                listed = self.storage.list(f"{base}/{folder}")
                out.update({f"{folder}/{n}": st for n, st in listed.items() if not is_ignored(Path(n))})
        return dict(sorted(out.items()))

    def scan_files(self, project: str) -> dict[str, Stat]:
        """landing/<project>/scans/: file name -> Stat (hidden and unfinished uploads included; callers
        decide what they look at)."""
        return self.storage.list(f"{LANDING}/{project}/scans")

    def fetch_landing(self, project: str) -> Path:
        """``landing_dir(project)`` with the project's files but the scans on disk (for S3: fetched into the
        cache, each once per version); its path."""
        for rel in self.project_files(project):
            self.storage.fetch(f"{LANDING}/{project}/{rel}")
        return self.landing_dir(project)

    def scan_listing(self, project: str) -> ScanListing:
        """landing/<project>/scans/ as ``io.scans.scan_listing`` sees a folder (epochs, ignored names, problems),
        listed through the storage: a folder, or the bucket's prefix (where a "folder" is a common prefix)."""
        base = f"{LANDING}/{project}/scans"
        if self.storage.is_local:
            return scan_listing(self.scans_dir(project))
        folder = self.scans_dir(project)
        entries = [(folder / name, None) for name in self.storage.list(base)]
        entries += [
            (folder / name, "unexpected folder; scan files must sit directly in scans/")
            for name in self.storage.list_dirs(base)
        ]
        if not entries and "scans" not in self.storage.list_dirs(f"{LANDING}/{project}"):
            raise InputError(folder, "no scan files: folder not found")
        return group_epochs(sorted(entries))

    def landing_scans(self, project: str, fetch: bool = True) -> ScanListing:
        """``scan_listing`` with the epochs' files on disk when ``fetch`` (for ``load_project(scans=...)``)."""
        listing = self.scan_listing(project)
        if fetch:
            for epoch in listing.epochs:
                for path in epoch.files:
                    self.storage.fetch(self.relpath(path))
        return listing

    def epochs(self, project: str, dates: Iterable[str] | None = None, fetch: bool = True) -> tuple[ScanEpoch, ...]:
        """The project's scans grouped by date (``io.scans.list_epochs``'s rules), with their local paths; only
        ``dates`` when given (ISO); their files fetched to disk when ``fetch``."""
        epochs = self.scan_listing(project).checked(self.scans_dir(project))
        if dates is not None:
            wanted = set(dates)
            epochs = tuple(e for e in epochs if e.key in wanted)
        if fetch:
            for epoch in epochs:
                for path in epoch.files:
                    self.storage.fetch(self.relpath(path))
        return epochs

    def hash_source(self, path: Path) -> tuple[str, str]:
        """(rel, sha256) of a landing file, for lineage."""
        return self.relpath(path), self.sha256(path)

    def sha256(self, path: Path) -> str:
        """The file's sha256, remembered in the lake (``.cache/sha256.json``) by what identifies its content
        without reading it: size, mtime, inode and ctime (which only the kernel sets, on any change). A scan
        is read once to be hashed, not on every run that uses it."""
        digest, hashed = self._sha256(Path(path))
        if hashed:
            self._save_hash_cache()
        return digest

    def sha256_files(self, paths: Iterable[Path]) -> list[str]:
        """``sha256`` of each file, the cache written once at the end (not once per file read)."""
        digests, hashed = [], False
        for path in paths:
            digest, read = self._sha256(Path(path))
            digests.append(digest)
            hashed |= read
        if hashed:
            self._save_hash_cache()
        return digests

    def _sha256(self, path: Path) -> tuple[str, bool]:
        """(the file's sha256, whether its bytes were read: the cache did not hold it)."""
        st = path.stat()
        key = f"{path.resolve()}"
        ident = [st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns]
        cache = self._hash_cache()
        if cache.get(key, (None,))[:4] == ident:
            return cache[key][4], False
        digest = sha256_file(path)
        cache[key] = [*ident, digest]
        return digest, True

    _HASHES = HASH_CACHE

    def _hash_cache(self) -> dict:
        if getattr(self, "_hashes", None) is None:
            self._hashes = read_hash_cache(self.root / self._HASHES) or {}  # an edited cache is not trusted
        return self._hashes

    def _save_hash_cache(self) -> None:
        # A cache: losing an entry costs one more read, nothing else. It carries a checksum of its entries, so
        # an edited cache is ignored (and named by verify) rather than believed.
        with contextlib.suppress(OSError), atomic_output(self.root / self._HASHES) as f:
            f.write(json.dumps({"entries": self._hashes, "check": _cache_check(self._hashes)}).encode())

    def read_provenance(self, rel: str) -> dict | None:
        """An asset file's provenance from its Parquet footer alone (None when the file is not there; from S3
        a few range reads of the object's end)."""
        try:
            with self.storage.open(rel) as f:
                meta = pq.read_schema(f).metadata or {}
        except (FileNotFoundError, OSError, pa.ArrowInvalid):
            return None
        try:
            return json.loads(meta.get(PROVENANCE_KEY, b"{}"))
        except ValueError:  # an edited footer: no provenance to go by (verify names the file)
            return None

    def sha256_of(self, rel: str) -> str:
        """sha256 of a lake file's bytes (from S3: of the cache's copy; remembered as ``sha256`` does)."""
        return self.sha256(self.storage.fetch(rel))

    def register_project(self, source: Path, name: str, on_revised=None) -> list[str]:
        """Put a project folder's input-contract files into landing/<name>/; return the files added.

        Each scan lands as a hard link where source and lake share a file system (no bytes copied), else as
        a reflink or a copy (``_links.link_or_clone``), or an upload to S3; the other inputs as a reflink or a
        copy (or an upload). Landing files are never modified. Scans only grow: a scan already in the landing
        copy with the same name and the same bytes is skipped; one with different bytes is refused (InputError
        naming it) before anything lands; scans only in the landing copy (uploaded there directly) stay. A scan
        withdrawn from the lake (``withdraw``) is not registered again while it has the same bytes. The
        project's other inputs (design, schedule, control points, project.toml) are the folder's: a revised one
        replaces the landing copy, and a landing one the folder no longer has leaves it — the earlier file is
        moved, unmodified, to ``withdrawn/<time>/<its path>`` (on S3: copied, then deleted) with a lineage row (a
        design revision re-materializes what derives from it; ``on_revised(rel, why, kept_at)`` hears of each).
        It is all or nothing: when one file cannot be moved or written (a full disk), what this call moved and
        added is put back and the error is one line.
        """
        source = Path(source)
        base = f"{LANDING}/{name}"
        withdrawn = set(self.withdrawals(name).values())
        in_folder = contract_files(source)
        pairs: list[tuple[Path, str]] = []
        revised: list[tuple[str, str]] = []  # (landing rel of a project input, why it leaves)
        for rel in in_folder:
            src, dest = source / rel, f"{base}/{rel}"
            is_dir = not self.storage.exists(dest) and bool(self.storage.list_dirs(dest))
            if self.storage.exists(dest) or is_dir:
                if not is_dir and self.storage.same_content(src, dest):
                    continue
                if rel.startswith("scans/") or is_dir:
                    fix = (
                        f"to replace it: progress-pipeline withdraw {name} {Path(rel).name} --lake {self.location},"
                        " then run again; or give the new file another name"
                        if rel.startswith("scans/")
                        else "give the new file another name, or use another project name or --lake"
                    )
                    raise InputError(
                        src,
                        f"differs from {self.uri(dest)}, already in the lake's landing area; landing files are never"
                        f" modified ({fix})",
                    )
                revised.append((rel, f"revised: replaced by {src}"))
            elif rel.startswith("scans/") and withdrawn and sha256_file(src) in withdrawn:
                continue
            pairs.append((src, rel))
        if not (self.storage.is_local and source.resolve() == Path(self.storage.path(base)).resolve()):
            keep = set(in_folder)
            revised += [
                (rel, f"not in the project folder {source} any more")
                for rel in self._landing_inputs(base)
                if rel not in keep
            ]
        stamp = dt.datetime.now(dt.timezone.utc).strftime("%Y%m%dT%H%M%S%fZ")
        moved: list[tuple[str, str, str | None]] = []
        added: list[str] = []
        src = source
        try:
            for rel, _ in revised:
                old, kept = f"{base}/{rel}", f"{base}/{WITHDRAWN}/{stamp}/{rel}"
                sha = sha256_file(self.storage.fetch(old)) if self.storage.exists(old) else None
                self.storage.move(old, kept)
                moved.append((old, kept, sha))
            for src, rel in pairs:
                # scans (large; LAS writers write new files) as hard links; the small inputs people edit in place
                # (a CSV, project.toml, an IFC saved over) as copies, so an edit cannot change the lake's copy
                self.storage.put_file(src, f"{base}/{rel}", link=rel.startswith("scans/"))
                added.append(rel)
        except OSError as err:
            for rel in added:
                self.storage.delete(f"{base}/{rel}")
            for old, kept, _ in reversed(moved):
                with contextlib.suppress(OSError):
                    self.storage.move(kept, old)
            raise LakeError(
                src,
                f"cannot put it into the lake's landing area {self.uri(base)}: {err.strerror or err}; nothing was"
                " added",
            ) from None
        for (rel, why), (old, kept, sha) in zip(revised, moved):
            self.append_lineage(
                {
                    "asset_key": f"{name}/{WITHDRAWN_ASSET}",
                    "project": name,
                    "asset": WITHDRAWN_ASSET,
                    "partition": None,
                    "parameters": to_json({"reason": why, "target": rel}),
                    "source_files": [old],
                    "source_hashes": [sha],
                    "output_file": kept,
                    "output_hash": sha,
                }
            )
            if on_revised is not None:
                on_revised(rel, why, kept)
        return added

    def _landing_inputs(self, base: str) -> list[str]:
        """The project inputs (not scans) in landing ``base``: what ``contract_files`` finds in a folder."""
        listed = self.storage.list(base)
        out = [n for n in PROJECT_FILES if n in listed]
        for folder in PROJECT_DIRS:
            if folder != "scans":
                out += [f"{folder}/{n}" for n in self.storage.list(f"{base}/{folder}") if not is_ignored(Path(n))]
        return out

    # ----------------------------------------------------------------------------------------- assets

    def has_asset(self, rel: str) -> bool:
        return self.storage.exists(rel)

    def asset_partitions(self, project: str, asset: str) -> list[str]:
        listed = self.storage.list(f"{ASSETS}/{project}/{asset}")
        return sorted(n.removesuffix(".parquet") for n in listed if n.endswith(".parquet") and not n.startswith("."))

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
        self.storage.write_bytes(rel, memoryview(buf))
        return Written(rel, digest, table.num_rows)

    def file_key(self, rel: str) -> tuple:
        """What identifies a file's current content without reading it (where, size, mtime, and inode or
        ETag): a file rewritten (atomically, by rename or PUT) gets a new key."""
        stat = self.storage.stat(rel)
        if stat is None:
            raise MissingInLake(rel, "not in the lake yet (materialize that asset first)")
        return (self.uri(rel), stat.size, stat.mtime_ns, stat.token)

    def read_asset(self, rel: str, sha256: str | None = None, *, expected: str | None = None) -> StoredAsset:
        """An asset file, its table and key-value metadata; ``sha256`` when the caller already knows it (it
        wrote the file), else computed from the bytes read. With ``expected`` (the sha256 its lineage records)
        a file whose bytes differ is refused before it is parsed."""
        try:
            raw = self.storage.read_bytes(rel)
        except FileNotFoundError:
            raise MissingInLake(rel, "not in the lake yet (materialize that asset first)") from None
        digest = sha256 or hashlib.sha256(raw).hexdigest()
        if expected is not None and digest != expected:
            raise TamperedInLake(
                rel,
                "its sha256 differs from the one its lineage records (edited since written?); run "
                "`progress-pipeline verify`, then materialize it again",
            )
        try:
            table = pq.read_table(pa.BufferReader(raw))
            meta = table.schema.metadata or {}
            provenance = json.loads(meta.get(PROVENANCE_KEY, b"{}"))
            data = json.loads(meta.get(DATA_KEY, b"{}"))
        except (pa.ArrowException, ValueError, OSError) as err:
            raise LakeError(rel, f"unreadable asset file: {' '.join(str(err).split())}") from None
        return StoredAsset(rel, digest, table, provenance, data)

    def asset_provenance(self, rel: str) -> dict | None:
        """The provenance of an asset file from its footer alone (None when there is no such file)."""
        return self.read_provenance(rel)

    def record_asset(
        self, rel: str, table: pa.Table, provenance: dict, data: dict | None, row: dict, *, keep_version: bool
    ) -> Written:
        """Write an asset file and append its lineage row as one step, under the project's lineage lock, so the
        newest row naming a file always describes the file there. With ``keep_version`` this version is also
        kept under archive/ (a reflink or a copy: its own file, so an edit of the current file in place cannot
        change the kept version; these assets are small) and the row names it."""
        project = row["project"]
        with holding(self._lineage_lock(project), wait_s=LINEAGE_LOCK_WAIT_S):
            written = self.write_asset(rel, table, provenance, data)
            version = None
            if keep_version:
                version = self.version_rel(project, row["asset"], row.get("partition"), written.sha256)
                if not self.storage.exists(version):  # the same bytes kept already
                    self.storage.copy(rel, version)
            self.append_lineage(
                {
                    **row,
                    "output_file": written.rel,
                    "output_hash": written.sha256,
                    "output_rows": written.rows,
                    "version_file": version,
                }
            )
        return written

    def retire(self, project: str, partition: str, why: str, assets: list[str] | None = None) -> list[str]:
        """Take a date's asset files out of assets/ (all of them, or ``assets``) into the archive, with a lineage
        row each (output hash null: no current file; ``version_file``: where it went). What a replaced or
        withdrawn scan produced stays retrievable; nothing derived from it counts as current any more."""
        check_partition(partition)
        if assets is None:  # every dated asset of the project
            assets = self.storage.list_dirs(f"{ASSETS}/{check_name(project)}")
        retired = []
        with holding(self._lineage_lock(project), wait_s=LINEAGE_LOCK_WAIT_S):
            for asset in assets:
                rel = self.asset_rel(project, asset, partition)
                if not self.storage.exists(rel):
                    continue
                sha = hashlib.sha256(self.storage.read_bytes(rel)).hexdigest()
                version = self.version_rel(project, asset, partition, sha)
                self.append_lineage(
                    {
                        "asset_key": f"{project}/{asset}",
                        "project": project,
                        "asset": asset,
                        "partition": partition,
                        "parameters": to_json({"retired": why, "sha256": sha}),
                        "output_file": rel,
                        "output_hash": None,
                        "version_file": version,
                    }
                )
                if self.storage.exists(version):
                    self.storage.delete(rel)
                else:
                    self.storage.move(rel, version)
                retired.append(rel)
        return retired

    def retire_dates_not_in(self, project: str, dates, why: str) -> list[str]:
        """``retire`` the files of every date of a project's dated assets that is not in ``dates`` (its landing
        scan dates): a date whose scans were deleted from landing leaves the current results with a lineage row
        per file, and what it gave stays retrievable in the archive."""
        present = set()
        for asset in self.storage.list_dirs(f"{ASSETS}/{check_name(project)}"):
            present |= {d for d in self.asset_partitions(project, asset) if _PARTITION_RE.match(d)}
        return [rel for date in sorted(present - set(dates)) for rel in self.retire(project, date, why)]

    def withdraw(self, project: str, target: str, reason: str = "") -> list[str]:
        """Take scans out of landing/<project>/scans/: one file (its name) or every pass of a date (YYYY-MM-DD).
        They move to landing/<project>/withdrawn/<time>/ (kept, never deleted), a lineage row records each
        (from where, to where, sha256, why), and the date's asset files are retired (``retire``). The upload
        sensor then sees the date's passes change (or vanish) and ``run`` no longer finds them; the same bytes
        are not registered again from a project folder. Returns the withdrawn files' new lake paths."""
        from .scans import scan_date, scan_listing

        self._local_only("withdraw")
        scans = self.scans_dir(check_name(project))
        name = Path(target).name
        if _PARTITION_RE.match(target):
            listing = scan_listing(scans)
            files = [f for e in listing.epochs if e.key == target for f in e.files]
            files += [Path(p.where) for p in listing.problems_of(target)]
        else:
            files = [scans / name] if (scans / name).is_file() or (scans / name).is_symlink() else []
        if not files:
            raise InputError(scans / name, "no such scan file or scan date in the lake's landing area")
        stamp = dt.datetime.now(dt.timezone.utc).strftime("%Y%m%dT%H%M%S%fZ")
        moved = []
        with holding(self.lock(project)):
            dates = set()
            for f in files:
                sha = sha256_file(f) if f.exists() else None
                dest = self.landing_dir(project) / WITHDRAWN / stamp / f.name
                dest.parent.mkdir(parents=True, exist_ok=True)
                old_rel = self.relpath(f) if f.exists() else f"{LANDING}/{project}/scans/{f.name}"
                try:
                    date = scan_date(f).isoformat()
                except InputError:
                    date = None
                os.rename(f, dest)
                self.append_lineage(
                    {
                        "asset_key": f"{project}/{WITHDRAWN_ASSET}",
                        "project": project,
                        "asset": WITHDRAWN_ASSET,
                        "partition": date,
                        "parameters": to_json({"reason": reason, "target": target}),
                        "source_files": [old_rel],
                        "source_hashes": [sha],
                        "output_file": f"{LANDING}/{project}/{WITHDRAWN}/{stamp}/{f.name}",
                        "output_hash": sha,
                    }
                )
                moved.append(f"{LANDING}/{project}/{WITHDRAWN}/{stamp}/{f.name}")
                if date:
                    dates.add(date)
            for date in sorted(dates):
                self.retire(project, date, f"scan withdrawn: {', '.join(f.name for f in files)}")
        return moved

    def record_unread(self, project: str) -> list[str]:
        """Record the sha256 of the files in landing/<project>/scans/ that are no scans (a README.md an uploader
        put there: left out with a warning, read by no step), so that, like every other landing file, their
        bytes are in the lineage and ``verify`` finds an edit. One lineage row (asset ``unread``) with them as
        its sources, for the files no row records yet: a file's first bytes are the ones it must keep (landing
        files are never modified; withdraw one to replace it). ``run``, ``as_built_cloud`` and the upload
        sensor call it whenever they list the folder. Returns the files recorded."""
        try:
            listing = self.scan_listing(check_name(project))
        except InputError:  # no scans/ folder: nothing there
            return []
        if not listing.ignored:
            return []
        with holding(self._lineage_lock(project), wait_s=LINEAGE_LOCK_WAIT_S):
            recorded = self.unread_files(project)
            new = [rel for rel in (self.relpath(path) for path, _ in listing.ignored) if rel not in recorded]
            hashes = []
            for rel in list(new):
                try:
                    hashes.append(self.sha256_of(rel))
                except OSError:  # gone meanwhile: the next listing decides
                    new.remove(rel)
            if new:
                self.append_lineage(
                    {
                        "asset_key": f"{project}/{UNREAD_ASSET}",
                        "project": project,
                        "asset": UNREAD_ASSET,
                        "parameters": to_json({"reason": "not a scan file: no step reads it"}),
                        "source_files": new,
                        "source_hashes": hashes,
                    }
                )
        return new

    def unread_files(self, project: str) -> dict[str, str]:
        """The landing files of a project that ``record_unread`` recorded and that are still there (not
        withdrawn since): lake path -> sha256."""
        rows = self.read_lineage(project, assets=[UNREAD_ASSET, WITHDRAWN_ASSET])
        out: dict[str, str] = {}
        for row in rows.itertuples():
            files, hashes = (list(v) if v is not None else [] for v in (row.source_files, row.source_hashes))
            for rel, sha in zip(files, hashes):
                if row.asset == WITHDRAWN_ASSET:
                    out.pop(rel, None)
                else:
                    out[rel] = sha
        return out

    def withdrawals(self, project: str) -> dict[str, str]:
        """Withdrawn scans of a project: their lake path under withdrawn/ -> sha256."""
        rows = self.read_lineage(project, assets=[WITHDRAWN_ASSET])
        return {r.output_file: r.output_hash for r in rows.itertuples() if r.output_hash}

    def history(self, project: str, asset: str, partition: str | None = None) -> pd.DataFrame:
        """Every version of an asset file, oldest first: run, when, the landing files it derives from, the
        version's own file (``version_file``; ``read_asset`` reads it) and its sha256 (null: retired)."""
        rows = self.read_lineage(project, assets=[asset])
        if partition is not None:
            rows = rows[rows["partition"] == partition]
        return rows.reset_index(drop=True)

    # ---------------------------------------------------------------------------------------- reports

    @contextlib.contextmanager
    def report_folder(self, project: str, *, pull: bool = True) -> Iterator[Path]:
        """``report_dir(project)`` to read and write the report in: on S3 its files are pulled into the cache
        first (``pull``: the render cache, the pictures the pages embed, the files the listing hashes; each
        downloaded once per version) and every file written is pushed back when the block ends without error."""
        with self.storage.local_folder(f"{REPORTS}/{project}", pull=pull) as folder:
            yield folder

    # ---------------------------------------------------------------------------------------- lineage

    def lineage_files(self, project: str | None = None, assets: list[str] | None = None) -> list[Path]:
        """The lineage files (of one project, of some assets), in the order they were written."""
        out = []
        for name in self.storage.names(LINEAGE):  # names only: a stat of every row file per call added up
            m = _LINEAGE_NAME_RE.match(name)
            if not m or (project is not None and m["project"] != project):
                continue
            if assets is not None and not any(
                m["rest"] == a or (m["rest"].startswith(f"{a}_") and _PARTITION_RE.match(m["rest"][len(a) + 1 :]))
                for a in assets
            ):
                continue
            out.append(self.lineage_dir / name)
        return out

    def _rows_for(self, rel: str) -> list[Path]:
        """The lineage files of the asset file ``rel`` (assets/<project>/<asset>[/<date>].parquet), oldest first."""
        parts = rel.removeprefix(f"{ASSETS}/").removesuffix(".parquet").split("/")
        if len(parts) not in (2, 3):
            return []
        project, asset, partition = parts[0], parts[1], parts[2] if len(parts) == 3 else None
        rest = f"{asset}_{partition}" if partition else asset
        return [p for p in self.lineage_files(project, [asset]) if _LINEAGE_NAME_RE.match(p.name)["rest"] == rest]

    def recorded_hash(self, rel: str) -> str | None:
        """The sha256 the newest lineage row of an asset file records (None: no row, or retired)."""
        files = self._rows_for(rel)
        if not files:
            return None
        row = self._lineage_table(files[-1]).to_pylist()[0]
        return row["output_hash"] if row["output_file"] == rel else None

    def run_wrote(self, run_id: str, project: str, asset: str) -> bool:
        """Whether run ``run_id`` has written (a lineage row of) the unpartitioned asset."""
        rel = self.asset_rel(project, asset)
        return any(p.name.split("_")[1] == run_id[:8] for p in self._rows_for(rel))

    def head_path(self, project: str) -> Path:
        return self.lineage_dir / f"_{check_name(project)}.head"

    def read_head(self, project: str) -> dict | None:
        try:
            return json.loads(self.storage.read_bytes(self.relpath(self.head_path(project))))
        except FileNotFoundError:
            return None

    def _lineage_bytes(self, path: Path) -> bytes:
        return self.storage.read_bytes(self.relpath(path))

    def _lineage_table(self, path: Path) -> pa.Table:
        return pq.read_table(pa.BufferReader(self._lineage_bytes(path)), schema=LINEAGE_SCHEMA)

    def append_lineage(self, row: dict) -> Path:
        """Write one lineage row as its own small Parquet file (append-safe: no file is ever rewritten).

        Rows of a project form a chain: the file's key-value metadata names its predecessor and that file's
        sha256 (the first chained file names every earlier one), and ``lineage/_<project>.head`` the newest
        file and its sha256. So an edit to any lineage file, or its removal, is found by ``verify``."""
        row = dict(row)
        project = check_name(row["project"])
        with holding(self._lineage_lock(project), wait_s=LINEAGE_LOCK_WAIT_S):
            when = row.get("materialized_at") or dt.datetime.now(dt.timezone.utc)
            row["materialized_at"] = when
            for name in LINEAGE_SCHEMA.names:
                row.setdefault(name, None)
            head = self.read_head(project)
            previous = head or {
                "files": {
                    p.name: hashlib.sha256(self._lineage_bytes(p)).hexdigest() for p in self.lineage_files(project)
                }
            }
            table = pa.Table.from_pylist([row], schema=LINEAGE_SCHEMA)
            table = table.replace_schema_metadata({**(table.schema.metadata or {}), PREVIOUS_KEY: to_json(previous)})
            part = f"_{row['partition']}" if row.get("partition") else ""
            name = f"{when:%Y%m%dT%H%M%S%f}Z_{(row.get('run_id') or 'norun')[:8]}_{project}_{row['asset']}{part}_{uuid.uuid4().hex[:8]}.parquet"
            sink = pa.BufferOutputStream()
            pq.write_table(table, sink)
            buf = sink.getvalue()
            path = self.lineage_dir / name
            self.storage.write_bytes(f"{LINEAGE}/{name}", memoryview(buf))
            head = head_record(name, hashlib.sha256(memoryview(buf)).hexdigest())
            self.storage.write_bytes(self.relpath(self.head_path(project)), json.dumps(head).encode())
        return path

    def read_lineage(self, project: str | None = None, assets: list[str] | None = None) -> pd.DataFrame:
        """All lineage rows (what ``pd.read_parquet("<lake>/lineage")`` gives), oldest first; of one project
        and some assets only, when given (read from those files alone)."""
        files = self.lineage_files(project, assets)
        if not files:
            return LINEAGE_SCHEMA.empty_table().to_pandas()
        if project is None and assets is None:  # one dataset read (the head files' "_" names are skipped)
            table = pq.read_table(self.storage.path(LINEAGE), filesystem=self.storage.fs, schema=LINEAGE_SCHEMA)
        else:
            table = pa.concat_tables([self._lineage_table(f) for f in files])
        return table.to_pandas().sort_values("materialized_at", kind="stable").reset_index(drop=True)


def _lineage_of(name: str) -> str | None:
    """The project of a lineage file (or head) named ``name``, or None."""
    if name.startswith("_") and name.endswith(".head"):
        return name[1:-5]
    m = _LINEAGE_NAME_RE.match(name)
    return m["project"] if m else None


def _cache_check(entries: dict) -> str:
    return hashlib.sha256(json.dumps(entries, sort_keys=True).encode()).hexdigest()


def read_hash_cache(path: Path) -> dict | None:
    """The hash cache's entries; {} when there is none, None when it is unreadable or edited (its checksum)."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        return {}
    except (ValueError, UnicodeDecodeError):
        return None
    if isinstance(data, dict) and "check" not in data and all(isinstance(v, list) for v in data.values()):
        return {}  # the unchecked format of earlier versions: not trusted, rewritten at the next hash
    if not isinstance(data, dict) or not isinstance(data.get("entries"), dict):
        return None
    return data["entries"] if data.get("check") == _cache_check(data["entries"]) else None


def head_record(name: str, sha256: str) -> dict:
    """A lineage head: the newest file, its sha256, and a checksum of both (an edit to the head shows as such)."""
    return {"file": name, "sha256": sha256, "check": hashlib.sha256(f"{name}:{sha256}".encode()).hexdigest()[:16]}


def contract_files(source: Path) -> list[str]:
    """Relative paths of the input-contract files of a project folder (hidden/partial files left out)."""
    out = [name for name in PROJECT_FILES if (source / name).is_file()]
    for folder in PROJECT_DIRS:
        d = source / folder
        if d.is_dir():
            out += [f"{folder}/{p.name}" for p in sorted(d.iterdir()) if p.is_file() and not is_ignored(p)]
    return out
