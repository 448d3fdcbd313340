"""The instance the command line records into: $DAGSTER_HOME when set, else <lake>/.dagster with the shipped
dagster.yaml (never overwritten); that configuration loads without a warning and queues runs; `ui` runs
`dagster dev` from the instance folder on loopback."""

from __future__ import annotations

import gc
import logging
import warnings
from pathlib import Path

import dagster as dg
import pytest

from progress_pipeline.errors import InputError
from progress_pipeline.orchestration import instance as inst
from progress_pipeline.tools.cli import main, serve_reports, ui_command
from progress_pipeline_tests.servers import free_port

REPO = Path(__file__).resolve().parents[2]


def test_the_lake_keeps_its_instance_unless_dagster_home_is_set(tmp_path, monkeypatch):
    monkeypatch.delenv("DAGSTER_HOME", raising=False)
    assert inst.instance_home(tmp_path / "lake") == (tmp_path / "lake" / ".dagster").absolute()
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "home"))
    assert inst.instance_home(tmp_path / "lake") == tmp_path / "home"
    monkeypatch.delenv("DAGSTER_HOME")
    with pytest.raises(InputError, match="DAGSTER_HOME"):
        inst.instance_home("s3://bucket/lake")  # an object-store lake has no folder for it


def test_a_new_instance_gets_the_shipped_configuration_and_keeps_an_edited_one(tmp_path, caplog):
    assert (REPO / "dagster.yaml").resolve() == inst.SHIPPED_CONFIG.resolve()  # the repo root's is the same file
    home = inst.prepare_home(tmp_path / "lake" / ".dagster")
    assert (home / "dagster.yaml").read_text() == inst.SHIPPED_CONFIG.read_text()
    assert "location_name: progress_pipeline" in (home / "workspace.yaml").read_text()
    # Earlier tests' garbage (an ephemeral instance's temporary folder) warns when collected ("Implicitly
    # cleaning up <TemporaryDirectory>", a ResourceWarning): collected first, and that category is not the question.
    gc.collect()
    with warnings.catch_warnings(record=True) as caught, caplog.at_level(logging.WARNING):
        warnings.simplefilter("always")
        warnings.simplefilter("ignore", ResourceWarning)
        with inst.open_instance(tmp_path / "lake") as instance:
            coordinator = instance.run_coordinator
            assert instance.is_persistent and Path(instance.root_directory) == home
    assert not caught and not caplog.records  # no "no dagster.yaml found", no deprecated key
    assert type(coordinator).__name__ == "QueuedRunCoordinator"
    assert coordinator.get_run_queue_config().max_concurrent_runs == 2
    (home / "dagster.yaml").write_text("telemetry:\n  enabled: false\n")  # the operator's own edit
    inst.prepare_home(home)
    assert (home / "dagster.yaml").read_text() == "telemetry:\n  enabled: false\n"


def test_ui_runs_dagster_dev_from_the_instance_folder_on_loopback(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DAGSTER_HOME", raising=False)
    argv, env, cwd = ui_command(tmp_path / "lake", port=3111)
    home = (tmp_path / "lake" / ".dagster").absolute()
    assert Path(argv[0]).name == "dagster" and argv[1:] == [
        "dev", "-h", "127.0.0.1", "-p", "3111", "-w", str(home / "workspace.yaml"),
    ]  # fmt: skip
    assert cwd == home and env["DAGSTER_HOME"] == str(home)  # no "dagster.yaml in another folder" warning
    assert env["PROGRESS_PIPELINE_LAKE"] == str((tmp_path / "lake").absolute())
    assert env["PROGRESS_PIPELINE_REPORT_URL"] == "http://127.0.0.1:3112"  # the report server beside it
    assert main(["ui", "--lake", str(tmp_path / "lake"), "--print-command"]) == 0
    assert f"cd {home} && DAGSTER_HOME={home}" in capsys.readouterr().out


def test_the_report_server_serves_the_lakes_reports_read_only(tmp_path):
    import urllib.error
    import urllib.request

    picture = tmp_path / "lake" / "reports" / "tiny-bridge" / "dagster" / "heat_map.png"
    picture.parent.mkdir(parents=True)
    picture.write_bytes(b"\x89PNG not really")
    port = free_port()
    server = serve_reports(tmp_path / "lake", "127.0.0.1", port)
    try:
        url = f"http://127.0.0.1:{port}/tiny-bridge/dagster/heat_map.png?v=1234"
        with urllib.request.urlopen(url, timeout=10) as resp:
            assert resp.read() == picture.read_bytes()
        with pytest.raises(urllib.error.HTTPError):  # nothing outside reports/
            urllib.request.urlopen(f"http://127.0.0.1:{port}/../landing/", timeout=10)
        request = urllib.request.Request(url, data=b"x", method="PUT")
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(request, timeout=10)
    finally:
        server.shutdown()
        server.server_close()


def test_report_command_names_the_missing_report(tmp_path, capsys):
    assert main(["report", "no-such-project", "--lake", str(tmp_path), "--print-only"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "no report yet" in err


def test_job_origin_matches_the_workspace_location():
    origin = inst.job_origin("truax_creek_demo_scan_dates_job")
    assert origin.job_name == "truax_creek_demo_scan_dates_job"
    assert origin.repository_origin.repository_name == "__repository__"
    assert origin.repository_origin.code_location_origin.location_name == "progress_pipeline"
    workspace = (REPO / "workspace.yaml").read_text()
    assert "location_name: progress_pipeline" in workspace and f"module_name: {inst.DEFINITIONS_MODULE}" in workspace


def test_backfill_daemon_submits_a_dagster_backfill_of_inputs_dates_and_roll_ups(tmp_path, monkeypatch, capsys):
    """`backfill --daemon` files a real Dagster asset backfill (the UI's Backfills tab) for the daemon to run."""
    import dagster as dg

    from progress_pipeline.io.lake import Lake
    from progress_pipeline_tests.builders import make_project

    monkeypatch.delenv("DAGSTER_HOME", raising=False)
    root = make_project(tmp_path / "tiny")
    lake = tmp_path / "lake"
    assert main(["backfill", str(root), "--lake", str(lake), "--daemon", "--dates", "2018-07-15"]) == 0
    assert "submitted to the daemon" in capsys.readouterr().out
    with inst.open_instance(Lake(lake).root) as instance:
        (backfill,) = instance.get_backfills()
        assert backfill.status.value == "REQUESTED"
        assert backfill.tags["progress_pipeline/project"] == "tiny-bridge"
        target = backfill.asset_backfill_data.target_subset
        raw = dg.AssetKey(["tiny_bridge", "raw_poc"])
        assert set(target.get_partitions_subset(raw).get_partition_keys()) == {"2018-07-15"}
        unpartitioned = {k.path[-1] for k in target.non_partitioned_asset_keys}
        assert {"registration_settings", "virtual_cloud", "poc_table", "progress_report"} <= unpartitioned
        assert instance.get_runs() == []  # nothing ran here: the daemon runs it


def test_a_run_keeps_its_sqlite_event_log_open_and_writes_it_with_normal_sync(tmp_path):
    """Dagster's SQLite event log opens and closes a connection per event; while ``execute_job`` runs, one held
    connection keeps the run's WAL from being checkpointed and deleted at every close, and Dagster's
    connections commit with ``synchronous=NORMAL`` (1), from the run's creation on (its planned events). Outside
    the run both are as Dagster leaves them: the WAL checkpointed away, new connections at SQLite's default
    FULL (2). Every event is still recorded."""
    import os

    import sqlalchemy

    def synchronous() -> int:
        engine = sqlalchemy.create_engine(f"sqlite:///{tmp_path / 'probe.db'}")
        with engine.connect() as conn:
            value = conn.exec_driver_sql("PRAGMA synchronous").scalar()
        engine.dispose()
        return value

    seen = {}

    @dg.asset
    def first(context) -> int:
        shard = context.instance.event_log_storage.path_for_shard(context.run.run_id)
        seen["wal_during_run"] = os.path.exists(shard + "-wal")  # several events were stored and closed by now
        seen["runs_wal_during_run"] = os.path.exists(
            os.path.join(context.instance.root_directory, "history", "runs.db-wal")
        )
        seen["sync_during_run"] = synchronous()
        return 1

    @dg.asset
    def second(first):
        return first + 1

    job = dg.Definitions(
        assets=[first, second], jobs=[dg.define_asset_job("both", executor_def=dg.in_process_executor)]
    ).resolve_job_def("both")
    with inst.open_instance(tmp_path / "lake") as instance:
        create = instance.create_run_for_job

        def created(*args, **kwargs):  # the run's shard is made here, its planned events stored: held already
            run = create(*args, **kwargs)
            shard = instance.event_log_storage.path_for_shard(run.run_id)
            seen["wal_after_creation"] = os.path.exists(shard + "-wal")
            seen["sync_at_creation"] = synchronous()
            return run

        instance.create_run_for_job = created
        result = inst.execute_job(instance, job)
        assert result.success
        shard = instance.event_log_storage.path_for_shard(result.run_id)
        stored = instance.get_records_for_run(result.run_id).records
        materialized = [
            r for r in stored if r.event_log_entry.dagster_event_type == dg.DagsterEventType.ASSET_MATERIALIZATION
        ]
    assert seen == {
        "wal_after_creation": True,
        "sync_at_creation": 1,
        "wal_during_run": True,
        "runs_wal_during_run": True,  # the run storage's too (the run's status was written by now)
        "sync_during_run": 1,
    }
    planned = [
        r for r in stored if r.event_log_entry.dagster_event_type == dg.DagsterEventType.ASSET_MATERIALIZATION_PLANNED
    ]
    assert len(planned) == 2  # written while held, recorded all the same
    assert len(materialized) == 2
    assert not os.path.exists(shard + "-wal")  # checkpointed once, when the held connection closed
    assert synchronous() == 2
