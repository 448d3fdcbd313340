"""Which Dagster instance the command line records into, so the UI shows what ``run``, ``demo`` and
``backfill`` did, and how runs are created there under the project's job names.

The instance is ``$DAGSTER_HOME`` when set, else ``<lake>/.dagster/``: one per lake, next to what it
describes, persistent (never Dagster's ephemeral instance). A folder this module creates gets the shipped
``dagster.yaml`` (``orchestration/dagster.yaml``, the same file as the repo root's) and a ``workspace.yaml``
naming the code location, so ``progress-pipeline ui`` (``dagster dev`` run from that folder) shows it. A
``dagster.yaml`` already there is never overwritten: after the first run it is yours to edit (run queue size).

Runs are created with the code location's origin (location ``progress_pipeline``, the repository of
``definitions.defs``), so the UI files them under their job, "View job" opens it and Re-execute launches
them again through the daemon. ``instance_home`` is the one place that decides the location
(``deploy/`` configures the production instance on top of it).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sqlite3
import sys
from collections.abc import Iterator, Mapping
from collections.abc import Set as AbstractSet
from pathlib import Path

import dagster as dg

from ..errors import InputError

HOME_ENV = "DAGSTER_HOME"
INSTANCE_DIR = ".dagster"  # inside the lake
SHIPPED_CONFIG = Path(__file__).with_name("dagster.yaml")
LOCATION_NAME = "progress_pipeline"  # workspace.yaml's location_name: runs are matched to it by this name
DEFINITIONS_MODULE = "progress_pipeline.orchestration.definitions"
REPOSITORY_NAME = "__repository__"  # the repository a dg.Definitions object becomes
WORKSPACE = f"""# The progress_pipeline code location (written by progress-pipeline; README, "Operating it in Dagster").
load_from:
  - python_module:
      module_name: {DEFINITIONS_MODULE}
      attribute: defs
      location_name: {LOCATION_NAME}
"""


def instance_home(lake_root: Path | str) -> Path:
    """``$DAGSTER_HOME`` when set, else ``<lake>/.dagster``."""
    if os.environ.get(HOME_ENV):
        return Path(os.environ[HOME_ENV]).absolute()
    if "://" in str(lake_root):
        raise InputError(HOME_ENV, f"not set: a lake at {lake_root} has no folder for the Dagster instance")
    return Path(lake_root).absolute() / INSTANCE_DIR


def prepare_home(home: Path) -> Path:
    """Create the instance folder with the shipped ``dagster.yaml`` and a ``workspace.yaml`` where missing."""
    home.mkdir(parents=True, exist_ok=True)
    if not (home / "dagster.yaml").exists() and not (home / "dagster.yml").exists():
        shutil.copyfile(SHIPPED_CONFIG, home / "dagster.yaml")
    if not (home / "workspace.yaml").exists():
        (home / "workspace.yaml").write_text(WORKSPACE)
    return home


@contextlib.contextmanager
def open_instance(lake_root: Path | str) -> Iterator[dg.DagsterInstance]:
    """The persistent instance the command line records into (see ``instance_home``)."""
    from dagster._core.instance.ref import InstanceRef

    home = prepare_home(instance_home(lake_root))
    with dg.DagsterInstance.from_ref(InstanceRef.from_dir(str(home))) as instance:
        yield instance


def job_origin(job_name: str):
    """The origin the UI's code location gives its runs (workspace.yaml: module, attribute, location name)."""
    from dagster._core.remote_origin import (
        ManagedGrpcPythonEnvCodeLocationOrigin,
        RemoteJobOrigin,
        RemoteRepositoryOrigin,
    )
    from dagster._core.types.loadable_target_origin import LoadableTargetOrigin

    target = LoadableTargetOrigin(executable_path=sys.executable, module_name=DEFINITIONS_MODULE, attribute="defs")
    location = ManagedGrpcPythonEnvCodeLocationOrigin(target, location_name=LOCATION_NAME)
    return RemoteJobOrigin(RemoteRepositoryOrigin(location, REPOSITORY_NAME), job_name)


def execute_job(
    instance: dg.DagsterInstance,
    job_def: dg.JobDefinition,
    *,
    partition: str | None = None,
    asset_selection: list[dg.AssetKey] | None = None,
    run_config: Mapping | None = None,
    tags: Mapping[str, str] | None = None,
    leave_out_checks: AbstractSet[str] = frozenset(),
):
    """Run ``job_def`` (optionally a subset of its assets, one partition) in this process, recorded in
    ``instance`` as a run of that job of the code location: what ``dagster job execute`` does, plus the origin
    the UI needs to re-execute it; the asset checks named in ``leave_out_checks`` do not run. Returns the run's
    result (``success``, ``run_id``, ``all_events``)."""
    from dagster._core.definitions.job_base import InMemoryJob
    from dagster._core.execution.api import create_execution_plan, execute_run
    from dagster._core.utils import make_new_run_id

    run_tags = {**job_def.run_tags, **(tags or {})}
    if partition is not None:
        run_tags.update(job_def.get_tags_for_partition_key(partition, selected_asset_keys=asset_selection))
    job = InMemoryJob(job_def)
    selected = frozenset(asset_selection) if asset_selection else None
    checks = None
    if leave_out_checks:  # a check subset needs the assets named too (else the subset is the checks alone)
        selected = selected or frozenset(job_def.asset_layer.executable_asset_keys)
        every = job_def.asset_layer.asset_graph.asset_check_keys
        checks = frozenset(k for k in every if k.name not in leave_out_checks and k.asset_key in selected)
    planned = job.get_subset(asset_selection=selected, asset_check_selection=checks) if selected else job
    ref = instance.get_ref() if instance.is_persistent else None  # tests may pass an ephemeral instance
    plan = create_execution_plan(planned, run_config=dict(run_config or {}), instance_ref=ref, tags=run_tags)
    run_id = make_new_run_id()
    with _wal_kept_open(instance, run_id):  # from the run's creation on: its planned events are written too
        run = instance.create_run_for_job(
            job_def=planned.get_definition(),
            execution_plan=plan,
            run_id=run_id,
            run_config=dict(run_config or {}),
            tags=run_tags,
            asset_selection=selected,
            remote_job_origin=job_origin(job_def.name),
            status=dg.DagsterRunStatus.NOT_STARTED,
        )
        return execute_run(job, run, instance)


@contextlib.contextmanager
def _wal_kept_open(instance: dg.DagsterInstance, run_id: str) -> Iterator[None]:
    """While the run is created and executes, hold one idle connection to the run's and the index's SQLite
    event log and to the run storage, and open Dagster's own connections with ``synchronous=NORMAL``.

    Dagster's SQLite event log opens, commits and closes a connection for every event (~90 a date run). The
    close of a WAL database's last connection checkpoints it and deletes the WAL (syncs every time); with ours
    open it is not the last, and the checkpoint waits for ours to close. ``synchronous=NORMAL`` is SQLite's
    setting for WAL databases (safe from corruption; a power cut may lose the last events, an application
    crash none): the commit no longer waits for its own sync. Together 3.1-4.0 -> 1.7-3.1 s of event writes
    for a two-date project on this machine under load (docs/performance.md, "Dagster's event writes"). The
    run's shard is made by the run's creation (which stores its planned events): it is held from the first of
    Dagster's connections that finds it in WAL mode, so those events are written the same way. Nothing
    changes in what is written; on other storage (Postgres) this does nothing."""
    from dagster._core.storage.event_log.sqlite.sqlite_event_log import INDEX_SHARD_NAME, SqliteEventLogStorage
    from sqlalchemy import event
    from sqlalchemy.engine import Engine

    storage = instance.event_log_storage
    if not isinstance(storage, SqliteEventLogStorage):
        yield
        return

    waiting = {os.path.realpath(storage.path_for_shard(shard)) for shard in (run_id, INDEX_SHARD_NAME)}
    # Beside them (Dagster's SQLite layout: history/runs/<shard>.db), the run storage's history/runs.db, written
    # the same way as the run starts, runs, ends.
    history = os.path.dirname(os.path.dirname(storage.path_for_shard(INDEX_SHARD_NAME)))
    waiting.add(os.path.realpath(os.path.join(history, "runs.db")))
    kept = []

    def hold(path: str) -> None:
        conn = sqlite3.connect(path, timeout=30)
        conn.execute("SELECT count(*) FROM sqlite_master").fetchall()  # maps the WAL index, holds no lock
        kept.append(conn)
        waiting.discard(path)

    def normal_sync(dbapi_connection, _record) -> None:
        if isinstance(dbapi_connection, sqlite3.Connection):
            dbapi_connection.execute("PRAGMA synchronous=NORMAL")
            if waiting:  # the run's shard is made with the run: held from its first connection in WAL mode on
                path = os.path.realpath(dbapi_connection.execute("PRAGMA database_list").fetchone()[2] or "")
                if path in waiting and dbapi_connection.execute("PRAGMA journal_mode").fetchone()[0] == "wal":
                    hold(path)

    event.listen(Engine, "connect", normal_sync)
    try:
        for path in sorted(waiting):
            if os.path.exists(path):  # the index, the runs (the run's shard is made when the run is created)
                hold(path)
        yield
    finally:
        event.remove(Engine, "connect", normal_sync)
        for conn in kept:
            conn.close()
