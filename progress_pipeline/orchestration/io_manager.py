"""The lake as Dagster's IO manager: it owns every path, the Parquet encoding, provenance and lineage, so an
asset body only computes.

* ``handle_output`` encodes the value (``codec.CODECS``), writes ``assets/<project>/<asset>[/<date>].parquet``
  atomically with its provenance in the file's key-value metadata (asset, run, code version, parameters, the
  lake files this step read, the landing files behind them, the design key it was computed under), appends
  the materialization's lineage row (both under the project's lineage lock: ``Lake.record_asset``), keeps the
  version under ``archive/`` for the result assets (``HISTORY``), and attaches path, sha256 and rows to the
  materialization.
* ``load_input`` reads an upstream asset's file for the same date, or for a roll-up every date of the
  project that has one (``Dated``: the dates present, the ones registered but missing, and which version of
  each was read). A file read that this process did not write is checked against the sha256 its lineage
  records first: an edited file fails the step with one line instead of entering a result. A run that wrote
  the project inputs reads its own settings, never another run's. What a step read is remembered for its
  outputs' provenance. Within one run a file is decoded once while it is unchanged, the virtual cloud once per
  process (``SHARED_ACROSS_RUNS``).
* Each run holds its project's lock in the lake (``io/locks.py``) for as long as it executes: shared for date
  and roll-up runs, exclusive for a run that writes the project inputs; the command line holds it already.
  Having it, the run removes the temp files that writers killed mid-write left in the project.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import re
from collections import OrderedDict
from collections.abc import Mapping

import dagster as dg
from pydantic import Field, PrivateAttr

from ..errors import PipelineError
from ..io.lake import LAKE_ENV, Lake, StoredAsset, default_lake_root, to_json
from ..io.locks import holding
from . import codec
from .jobs import WRITES_INPUTS

PROJECT_KEY = "progress_pipeline/project"  # definition metadata of every asset: its landing project name
# Decoded values a run keeps: every input of a date run at once (settings, design, virtual cloud, scan,
# registration, segments: at 4 the scan was evicted before raw_poc read it again, 0.66 s at 6 M points).
CACHED_VALUES = 8
# Decoded across the runs of one process (``run``, ``backfill`` and ``demo`` execute a run per date): the
# virtual cloud, whose derived structures (KD-trees, surface cells, the registration's thinned design; 2-3 s
# at 6 M points) are built once per cloud object, so every date of the process reuses them. Same identity as
# the run's own cache (the file's key: a rewritten file is a new key), at most SHARED_VALUES clouds.
SHARED_ACROSS_RUNS = frozenset({"virtual_cloud"})
SHARED_VALUES = 2
_shared: OrderedDict = OrderedDict()
# Assets whose every version is kept under archive/ (results and the small per-date tables); the clouds are
# derived from landing files, which the lake keeps (withdrawn ones too), and are large.
HISTORY = frozenset(codec.CODECS) - {"as_built_cloud", "virtual_cloud", "segments"}
# Clouds the same run (the virtual cloud: the same process) reads next: kept as written, decoded from the table
# just encoded (the file's columns, exactly) and the metadata as the file holds it (JSON), instead of reading
# the file back (a 6 M-point epoch: 0.19 s to read and unzip the scan's 13 MB, 0.15 s the virtual cloud's 7 MB).
DECODED_ON_WRITE = frozenset({"virtual_cloud", "as_built_cloud", "segments"})
INPUT_ASSETS = ("design_elements", "schedule", "precedence", "registration_settings")
RUN_LOCK_WAIT_S = 6 * 3600.0  # a daemon run waits this long for a command-line run of its project


def _json_round_trip(value) -> dict:
    """``value`` as read back from an asset file's key-value metadata (``Lake.write_asset`` writes ``to_json``)."""
    return json.loads(to_json(value or {}))


class Dated(Mapping):
    """A roll-up's input: date -> that date's value, for the dates whose file is in the lake (sorted),
    ``missing``: the project's registered dates that have none (failed, or not run yet), and ``versions``:
    date -> the version read (sha256, run id, design key)."""

    def __init__(self, values: dict, missing: list[str], versions: dict | None = None):
        self._values, self.missing = dict(sorted(values.items())), sorted(missing)
        self.versions = dict(sorted((versions or {}).items()))

    def __getitem__(self, date):
        return self._values[date]

    def __iter__(self):
        return iter(self._values)

    def __len__(self):
        return len(self._values)


class _StepInputs:
    """What one step read: lake files (rel -> sha256), landing sources, upstream code versions, parameters."""

    def __init__(self):
        self.inputs: dict[str, str] = {}
        self.sources: dict[str, str] = {}
        self.code_versions: set[str] = set()
        self.parameters: dict | None = None
        self.design_key: str | None = None

    def add(self, stored: StoredAsset) -> None:
        self.inputs[stored.rel] = stored.sha256
        self.sources.update(stored.provenance.get("sources", {}))
        self.code_versions.update(stored.provenance.get("code_versions", []))
        if stored.provenance.get("asset") == "registration_settings" or self.parameters is None:
            self.parameters = stored.provenance.get("parameters") or {}
        if stored.provenance.get("asset") == "registration_settings":
            self.design_key = stored.data.get("design_key") or None
        elif self.design_key is None and stored.provenance.get("design_key"):
            self.design_key = stored.provenance["design_key"]


def run_lock_mode(project_keys: list[list[str]]) -> dict[str, bool]:
    """project -> exclusive?, from a run's asset keys (prefix = project with '_' for '-'): exclusive when the
    run writes the project inputs."""
    out: dict[str, bool] = {}
    for path in project_keys:
        project = path[0].replace("_", "-")
        out[project] = out.get(project, False) or path[-1] in INPUT_ASSETS
    return out


def _step_asset_keys(run) -> list[list[str]]:
    """[project prefix, asset] of a run's steps (``<project prefix>__<asset>``): an in-process ``materialize``
    names its assets only there (its run has no asset selection)."""
    steps = (run.step_keys_to_execute or []) if run is not None else []
    keys = [key.rsplit("__", 1) for key in steps if "__" in key]
    return [key for key in keys if re.fullmatch(r"[a-z0-9_]+", key[0])]


def _step_projects(run) -> set[str]:
    """The projects of a run's steps."""
    return set(run_lock_mode(_step_asset_keys(run)))


class LakeIOManager(dg.ConfigurableIOManager):
    """Asset values in the data lake (Parquet + lineage). ``root`` empty: ``$PROGRESS_PIPELINE_LAKE`` or ./data_lake."""

    root: str = Field(default="", description=f"lake folder or s3://BUCKET/PREFIX; empty: ${LAKE_ENV} or ./data_lake")
    _reads: dict = PrivateAttr(default_factory=dict)
    _cache: OrderedDict = PrivateAttr(default_factory=OrderedDict)
    _written: dict = PrivateAttr(default_factory=dict)  # file key -> sha256 of the files this process wrote
    _inputs_by_run: dict = PrivateAttr(default_factory=dict)  # (run, rel) -> sha256 of project inputs read

    @property
    def lake(self) -> Lake:
        return Lake(default_lake_root(self.root))

    @contextlib.contextmanager
    def yield_for_execution(self, context: dg.InitResourceContext):
        """Hold the lock of every project the run materializes while it executes (``io/locks.py``), and first
        remove the temp files killed writers left in those projects (``Lake.reap_stale_temps``)."""
        run = context.run
        keys = [k.path for k in (run.asset_selection or [])] if run is not None else []
        modes = run_lock_mode(keys)
        if run is not None and not keys and run.tags.get(PROJECT_KEY):  # a whole job launched from the UI
            modes = {run.tags[PROJECT_KEY]: run.job_name.endswith(WRITES_INPUTS)}
        elif not modes:  # an in-process ``materialize``: its steps name the assets
            modes = run_lock_mode(_step_asset_keys(run))
        with contextlib.ExitStack() as stack:
            for project, exclusive in sorted(modes.items()):
                stack.enter_context(holding(self.lake.lock(project), shared=not exclusive, wait_s=RUN_LOCK_WAIT_S))
            for project in sorted(set(modes) | _step_projects(run)):
                self.lake.reap_stale_temps(project)  # only temp files whose writer process is gone
            with super().yield_for_execution(context) as value:
                yield value

    # -------------------------------------------------------------------------------------------- read

    def _checked(self, rel: str, known: str | None) -> StoredAsset:
        """The stored asset; unless this process wrote it, its sha256 checked against the lineage first."""
        return self.lake.read_asset(rel, known, expected=None if known else self.lake.recorded_hash(rel))

    def _read(self, rel: str) -> tuple[StoredAsset, object]:
        asset = rel.split("/")[2].removesuffix(".parquet")
        key = self.lake.file_key(rel)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        if asset in SHARED_ACROSS_RUNS and key in _shared:
            _shared.move_to_end(key)
            stored, value = _shared[key]
        else:
            stored = self._checked(rel, self._written.get(key))
            value = codec.CODECS[asset][1](stored.table, stored.data)
        self._keep(key, asset, stored, value)
        return stored, value

    def _keep(self, key: tuple, asset: str, stored: StoredAsset, value) -> None:
        if asset in SHARED_ACROSS_RUNS:
            _shared[key] = (stored, value)
            while len(_shared) > SHARED_VALUES:
                _shared.popitem(last=False)
        self._cache[key] = (stored, value)
        while len(self._cache) > CACHED_VALUES:
            self._cache.popitem(last=False)

    def _step_inputs(self, run_id: str, step_key: str) -> _StepInputs:
        return self._reads.setdefault((run_id, step_key), _StepInputs())

    def _same_inputs_in_run(self, run_id: str, stored: StoredAsset) -> None:
        """A run never mixes project inputs: the settings it wrote (or first read) are the ones it reads."""
        if stored.provenance.get("asset") not in INPUT_ASSETS:
            return
        wrote = self.lake.run_wrote(run_id, stored.provenance.get("project", ""), stored.provenance["asset"])
        first = self._inputs_by_run.setdefault((run_id, stored.rel), stored.sha256)
        if (wrote and stored.provenance.get("run_id") != run_id) or first != stored.sha256:
            raise PipelineError(
                stored.rel,
                f"rewritten by run {str(stored.provenance.get('run_id'))[:8]} while run {run_id[:8]} uses it; "
                "this run stops rather than mix two runs' settings (run it again)",
            )

    def load_input(self, context: dg.InputContext):
        spec_meta = context.upstream_output.definition_metadata or {}
        project = spec_meta[PROJECT_KEY]
        asset = context.asset_key.path[-1]
        step = context.step_context
        reads = self._step_inputs(step.run_id, step.step.key)
        lake = self.lake
        if not context.has_asset_partitions:
            stored, value = self._read(lake.asset_rel(project, asset))
            self._same_inputs_in_run(step.run_id, stored)
            reads.add(stored)
            return value
        if context.has_partition_key:  # a date's step reads that date
            stored, value = self._read(lake.asset_rel(project, asset, context.asset_partition_key))
            reads.add(stored)
            return value
        # a roll-up reads every date of the project that has a file
        present = set(lake.asset_partitions(project, asset))
        wanted = list(context.asset_partition_keys)
        values, versions = {}, {}
        for date in wanted:
            if date in present:
                rel = lake.asset_rel(project, asset, date)
                stored = self._checked(rel, self._written.get(lake.file_key(rel)))  # each read once: no cache
                reads.add(stored)
                values[date] = codec.CODECS[asset][1](stored.table, stored.data)
                versions[date] = {
                    "sha256": stored.sha256,
                    "run_id": stored.provenance.get("run_id"),
                    "design_key": stored.provenance.get("design_key"),
                    "file": rel,
                }
        return Dated(values, [d for d in wanted if d not in present], versions)

    # ------------------------------------------------------------------------------------------- write

    def handle_output(self, context: dg.OutputContext, obj) -> None:
        spec = context.asset_spec
        project = (spec.metadata or {})[PROJECT_KEY]
        asset = context.asset_key.path[-1]
        partition = context.partition_key if context.has_partition_key else None
        reads = self._step_inputs(context.run_id, context.step_key)
        sources = {**reads.sources, **(getattr(obj, "sources", None) or {})}
        parameters = obj.parameters if isinstance(obj, codec.Settings) else (reads.parameters or {})
        design_key = obj.design_key if isinstance(obj, codec.Settings) else reads.design_key
        code_version = spec.code_version or ""
        versions = sorted(reads.code_versions | {code_version})
        key = "/".join(context.asset_key.path)
        provenance = {
            "asset_key": key,
            "project": project,
            "asset": asset,
            "partition": partition,
            "run_id": context.run_id,
            "code_version": code_version,
            "parameters": parameters,
            "inputs": reads.inputs,
            "sources": sources,
            "code_versions": versions,
            "design_key": design_key,
            "written_at": dt.datetime.now(dt.timezone.utc).isoformat(),
        }
        if isinstance(obj, codec.AsBuiltCloud) and obj.units:  # the date's scan: the CRS its files declare
            provenance["scan_crs"] = obj.units
        table, data = codec.CODECS[asset][0](obj)
        lake = self.lake
        ordered = sorted(sources.items())
        row = {
            "asset_key": key,
            "project": project,
            "asset": asset,
            "partition": partition,
            "run_id": context.run_id,
            "code_version": code_version,
            "parameters": to_json(parameters),
            "input_files": list(reads.inputs),
            "input_hashes": list(reads.inputs.values()),
            "source_files": [f for f, _ in ordered],
            "source_hashes": [h for _, h in ordered],
            "upstream_code_versions": versions,
        }
        rel = lake.asset_rel(project, asset, partition)
        written = lake.record_asset(rel, table, provenance, data, row, keep_version=asset in HISTORY)
        file_key = lake.file_key(written.rel)
        self._written[file_key] = written.sha256
        if asset in DECODED_ON_WRITE:  # what a read of the file gives, without reading it back
            stored = StoredAsset(
                written.rel, written.sha256, table, _json_round_trip(provenance), _json_round_trip(data)
            )
            self._keep(file_key, asset, stored, codec.CODECS[asset][1](table, stored.data))
        context.add_output_metadata(
            {
                "path": dg.MetadataValue.path(lake.uri(written.rel)),
                "sha256": written.sha256,
                "rows": dg.MetadataValue.int(written.rows),
                **({"design_key": design_key} if design_key else {}),
            }
        )
