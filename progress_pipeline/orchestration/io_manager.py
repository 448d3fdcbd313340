"""The lake as Dagster's IO manager: it owns every path, the Parquet encoding, provenance and lineage, so an
asset body only computes.

* ``handle_output`` encodes the value (``codec.CODECS``), writes ``assets/<project>/<asset>[/<date>].parquet``
  atomically with its provenance in the file's key-value metadata (asset, run, code version, parameters, the
  lake files this step read, the landing files behind them), appends the materialization's lineage row, and
  attaches path, sha256 and rows to the materialization.
* ``load_input`` reads an upstream asset's file for the same date, or for a roll-up every date of the
  project that has one (``Dated``: the dates present and the ones registered but missing). What a step read
  is remembered for its outputs' provenance. Within one process a file is decoded once while it is unchanged
  (a date's cropped scan feeds three steps).
"""

from __future__ import annotations

import datetime as dt
from collections import OrderedDict
from collections.abc import Mapping

import dagster as dg
from pydantic import Field, PrivateAttr

from ..io.lake import LAKE_ENV, Lake, StoredAsset, default_lake_root, to_json
from . import codec

PROJECT_KEY = "progress_pipeline/project"  # definition metadata of every asset: its landing project name
CACHED_VALUES = 4


class Dated(Mapping):
    """A roll-up's input: date -> that date's value, for the dates whose file is in the lake (sorted), and
    ``missing``: the project's registered dates that have none (failed, or not run yet)."""

    def __init__(self, values: dict, missing: list[str]):
        self._values, self.missing = dict(sorted(values.items())), sorted(missing)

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

    def add(self, stored: StoredAsset) -> None:
        self.inputs[stored.rel] = stored.sha256
        self.sources.update(stored.provenance.get("sources", {}))
        self.code_versions.update(stored.provenance.get("code_versions", []))
        if stored.provenance.get("asset") == "registration_settings" or self.parameters is None:
            self.parameters = stored.provenance.get("parameters") or {}


class LakeIOManager(dg.ConfigurableIOManager):
    """Asset values in the data lake (Parquet + lineage). ``root`` empty: ``$PROGRESS_PIPELINE_LAKE`` or ./data_lake."""

    root: str = Field(default="", description=f"lake folder; empty: ${LAKE_ENV} or ./data_lake")
    _reads: dict = PrivateAttr(default_factory=dict)
    _cache: OrderedDict = PrivateAttr(default_factory=OrderedDict)
    _written: dict = PrivateAttr(default_factory=dict)  # file key -> sha256 of the files this process wrote

    @property
    def lake(self) -> Lake:
        return Lake(default_lake_root(self.root))

    # -------------------------------------------------------------------------------------------- read

    def _read(self, rel: str) -> tuple[StoredAsset, object]:
        asset = rel.split("/")[2].removesuffix(".parquet")
        key = self.lake.file_key(rel)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        stored = self.lake.read_asset(rel, self._written.get(key))
        value = codec.CODECS[asset][1](stored.table, stored.data)
        self._cache[key] = (stored, value)
        while len(self._cache) > CACHED_VALUES:
            self._cache.popitem(last=False)
        return stored, value

    def _step_inputs(self, run_id: str, step_key: str) -> _StepInputs:
        return self._reads.setdefault((run_id, step_key), _StepInputs())

    def load_input(self, context: dg.InputContext):
        spec_meta = context.upstream_output.definition_metadata or {}
        project = spec_meta[PROJECT_KEY]
        asset = context.asset_key.path[-1]
        step = context.step_context
        reads = self._step_inputs(step.run_id, step.step.key)
        lake = self.lake
        if not context.has_asset_partitions:
            stored, value = self._read(lake.asset_rel(project, asset))
            reads.add(stored)
            return value
        if context.has_partition_key:  # a date's step reads that date
            stored, value = self._read(lake.asset_rel(project, asset, context.asset_partition_key))
            reads.add(stored)
            return value
        # a roll-up reads every date of the project that has a file
        present = set(lake.asset_partitions(project, asset))
        wanted = list(context.asset_partition_keys)
        values = {}
        for date in wanted:
            if date in present:
                stored = lake.read_asset(lake.asset_rel(project, asset, date))  # each read once: no cache
                reads.add(stored)
                values[date] = codec.CODECS[asset][1](stored.table, stored.data)
        return Dated(values, [d for d in wanted if d not in present])

    # ------------------------------------------------------------------------------------------- write

    def handle_output(self, context: dg.OutputContext, obj) -> None:
        spec = context.asset_spec
        project = (spec.metadata or {})[PROJECT_KEY]
        asset = context.asset_key.path[-1]
        partition = context.partition_key if context.has_partition_key else None
        reads = self._step_inputs(context.run_id, context.step_key)
        sources = {**reads.sources, **(getattr(obj, "sources", None) or {})}
        parameters = obj.parameters if isinstance(obj, codec.Settings) else (reads.parameters or {})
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
            "written_at": dt.datetime.now(dt.timezone.utc).isoformat(),
        }
        table, data = codec.CODECS[asset][0](obj)
        lake = self.lake
        written = lake.write_asset(lake.asset_rel(project, asset, partition), table, provenance, data)
        self._written[lake.file_key(written.rel)] = written.sha256
        ordered = sorted(sources.items())
        lake.append_lineage(
            {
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
                "output_file": written.rel,
                "output_hash": written.sha256,
                "output_rows": written.rows,
            }
        )
        context.add_output_metadata(
            {
                "path": dg.MetadataValue.path(str(lake.abspath(written.rel))),
                "sha256": written.sha256,
                "rows": dg.MetadataValue.int(written.rows),
            }
        )
