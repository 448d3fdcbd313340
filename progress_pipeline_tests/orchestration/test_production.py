"""The production deployment on one machine, with real servers on 127.0.0.1: PostgreSQL (Debian's server) holding
the Dagster instance of deploy/dagster.yaml, a moto S3 server holding the lake (``s3://`` URL, endpoint and
credentials from the AWS_* variables) and the steps' logs, and Dagster's own processes as deploy/ runs them (a
code server, the daemon, the webserver).

* ``progress-pipeline run`` with DAGSTER_HOME holding deploy/dagster.yaml and an ``s3://`` lake records its runs
  in PostgreSQL, puts every asset in the bucket, and gives the same POC, provenance and lineage as a run on a
  local lake without any instance.
* The daemon's upload sensor picks up a scan uploaded to the bucket's landing prefix later; the run it starts
  shows in the webserver.
* A backfill handed to the daemon (``backfill --submit``, two dates at once) survives the daemon being killed
  and started again: it completes, every date computed exactly once.
"""

from __future__ import annotations

import contextlib
import io
import os
import time
from pathlib import Path

import dagster as dg
import numpy as np
import pandas as pd
import pytest
from dagster._core.scheduler.instigation import InstigatorType

from progress_pipeline.io.lake import Lake
from progress_pipeline.io.scans import write_las
from progress_pipeline.tools.cli import main
from progress_pipeline_tests import servers
from progress_pipeline_tests.builders import GEOREF, make_project, scan_points
from progress_pipeline_tests.dagster_servers import graphql, webserver_up

REPO = Path(__file__).resolve().parents[2]
PROJECT, BACKFILLED = "tiny-bridge", "tiny-backfill"
UPLOADED = "2018-07-22"  # the scan the sensor picks up
BUCKET, LAKE_URL = "progress-lake", "s3://progress-lake/lake"
BACKFILL_DATES = ["2018-07-01", "2018-07-15", "2018-07-29"]
SENSOR_SECONDS = 5  # ticks of the upload sensor (and the roll-ups' automation): often enough, not a CPU hog

pytestmark = pytest.mark.skipif(
    bool(servers.why_not_postgres() or servers.why_not_s3()),
    reason=servers.why_not_postgres() or servers.why_not_s3() or "",
)


def _cli(args: list[str], env: dict[str, str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        for key in ("DAGSTER_HOME", "DAGSTER_PG_URL", "DAGSTER_COMPUTE_LOGS_BUCKET"):
            mp.delenv(key, raising=False)
        for key, value in env.items():
            mp.setenv(key, value)
        rc = main(args)
    return rc, out.getvalue(), err.getvalue()


def _add_date(root: Path, date: str, seed: int) -> Path:
    """One more scan date of the tiny bridge (a fresh noisy scan of the day-2 state), one pass."""
    pts = scan_points(date, np.random.default_rng(seed))
    path = root / "scans" / f"{date}.las"
    write_las(path, pts - GEOREF[:3, 3], GEOREF[:3, 3])
    return path


def _poll(what: str, check, timeout: float, every: float = 1.0, services=()):
    deadline = time.monotonic() + timeout
    while True:
        got = check()
        if got:
            return got
        for service in services:
            assert service.proc.poll() is None, f"{service.name} exited:\n{service.tail()}"
        if time.monotonic() > deadline:
            logs = "\n".join(f"--- {s.name}\n{s.tail(15)}" for s in services)
            pytest.fail(f"{what}: not after {timeout:.0f} s\n{logs}")
        time.sleep(every)


@pytest.fixture(scope="module")
def deployment(tmp_path_factory):
    """PostgreSQL + S3 servers, the tiny bridge run through the CLI into the production instance, a second
    project landed for the backfill, then a code server, the daemon and the webserver on that instance."""
    base = tmp_path_factory.mktemp("production")
    with servers.postgres_server() as pg, servers.s3_server(base) as s3:
        s3.create_bucket(BUCKET)
        home = servers.deploy_home(base / "dagster_home", repo=REPO)
        lake = LAKE_URL
        env = {
            **s3.env,
            "DAGSTER_HOME": str(home),
            "DAGSTER_PG_URL": pg.url,
            "DAGSTER_COMPUTE_LOGS_BUCKET": BUCKET,
            "PROGRESS_PIPELINE_LAKE": lake,
            # the machine's cache of the bucket (shared by its processes)
            "PROGRESS_PIPELINE_CACHE": str(base / "cache"),
            "PROGRESS_PIPELINE_SENSOR_INTERVAL": str(SENSOR_SECONDS),
        }
        project = make_project(base / "tiny")
        started = time.monotonic()
        run = _cli(["run", str(project), "--no-report", "--export", str(base / "export")], env)
        run_seconds = time.monotonic() - started
        other = make_project(base / "other")
        toml = other / "project.toml"
        toml.write_text(toml.read_text().replace(f'name = "{PROJECT}"', f'name = "{BACKFILLED}"'))
        _add_date(other, BACKFILL_DATES[-1], seed=29)
        with _env(env):
            Lake(lake).register_project(other, BACKFILLED)

        process_env = {**os.environ, **env}
        process_env.pop("PYTEST_CURRENT_TEST", None)
        code_port, web_port = servers.free_port(), servers.free_port()
        workspace = servers.grpc_workspace(base / "workspace.yaml", code_port)
        code = servers.start_code_server(code_port, process_env, base, REPO)
        services = [code]
        try:
            servers.wait_for_port(code_port, 120, code.proc)
            daemon = servers.start_service(
                "daemon", ["dagster-daemon", "run", "-w", str(workspace)], process_env, base, REPO
            )
            web = servers.start_service(
                "webserver",
                ["dagster-webserver", "-h", "127.0.0.1", "-p", str(web_port), "-w", str(workspace)],
                process_env,
                base,
                REPO,
            )
            services += [daemon, web]
            yield {
                "base": base,
                "env": env,
                "process_env": process_env,
                "lake": lake,
                "project": project,
                "run": run,
                "run_seconds": run_seconds,
                "services": services,
                "daemon": daemon,
                "web_port": web_port,
                "workspace": workspace,
            }
        finally:
            for service in reversed(services):
                service.stop()


@contextlib.contextmanager
def _env(env: dict[str, str]):
    with pytest.MonkeyPatch.context() as mp:
        for key, value in env.items():
            mp.setenv(key, value)
        yield


@contextlib.contextmanager
def _instance(deployment):
    with _env(deployment["env"]), dg.DagsterInstance.get() as instance:
        yield instance


def _comparable(rows: pd.DataFrame, project: str) -> pd.DataFrame:
    """Lineage rows without what differs between any two runs (run ids, times, the output bytes that embed them)."""
    keep = ["asset", "partition", "code_version", "parameters", "input_files", "source_files", "source_hashes"]
    keep += ["upstream_code_versions", "output_file", "output_rows"]
    mine = rows[rows["project"] == project][keep].copy()
    for column in ("input_files", "source_files", "source_hashes", "upstream_code_versions"):
        mine[column] = mine[column].map(lambda v: tuple(v) if v is not None else ())
    return mine.sort_values(["asset", "partition"], na_position="first").reset_index(drop=True)


def test_cli_run_into_postgres_and_the_bucket_gives_the_poc_provenance_and_lineage_of_a_local_run(deployment, tmp_path):
    rc, _, err = deployment["run"]
    assert rc == 0, err
    with _instance(deployment) as instance:
        assert type(instance.run_storage).__name__ == "PostgresRunStorage"
        runs = instance.get_runs(filters=dg.RunsFilter(tags={"dagster/partition": "2018-07-15"}))
        assert [r.status for r in runs] == [dg.DagsterRunStatus.SUCCESS]
        event = instance.get_latest_materialization_event(dg.AssetKey(["tiny_bridge", "poc_table"]))
        assert event is not None and event.run_id in {r.run_id for r in instance.get_runs()}
        assert event.asset_materialization.metadata["path"].value.startswith(f"{LAKE_URL}/assets/{PROJECT}/")
    # every asset of the run is an object in the bucket
    from progress_pipeline.orchestration.assets import DATE_ASSETS, DESIGN_ASSETS, REPORT_ASSETS, ROLLUP_ASSETS

    with _env(deployment["env"]):
        s3_lake = Lake(LAKE_URL)
        stored = set(s3_lake.storage.walk(f"assets/{PROJECT}"))
        s3_lineage = s3_lake.read_lineage()
        s3_provenance = s3_lake.read_asset(s3_lake.asset_rel(PROJECT, "raw_poc", "2018-07-15")).provenance
    wanted = {f"{a}.parquet" for a in DESIGN_ASSETS + ROLLUP_ASSETS if a not in REPORT_ASSETS}
    wanted |= {f"{a}/{d}.parquet" for a in DATE_ASSETS if a not in REPORT_ASSETS for d in ("2018-07-01", "2018-07-15")}
    assert wanted <= stored, sorted(wanted - stored)
    # the same project on a local lake without any instance: the same table, provenance and lineage
    local = tmp_path / "lake"
    rc, _, err = _cli(
        ["run", str(deployment["project"]), "--no-report", "--lake", str(local), "--export", str(tmp_path)], {}
    )
    assert rc == 0, err
    production = pd.read_csv(deployment["base"] / "export" / "poc.csv")
    plain = pd.read_csv(tmp_path / "poc.csv")
    pd.testing.assert_frame_equal(production, plain)
    assert len(plain) == 8 and set(plain["scan_date"]) == {"2018-07-01", "2018-07-15"}
    local_lake = Lake(local)
    pd.testing.assert_frame_equal(_comparable(s3_lineage, PROJECT), _comparable(local_lake.read_lineage(), PROJECT))
    local_provenance = local_lake.read_asset(local_lake.asset_rel(PROJECT, "raw_poc", "2018-07-15")).provenance
    for key in ("sources", "code_versions", "parameters", "asset_key", "partition"):  # landing files with hashes
        assert s3_provenance[key] == local_provenance[key], key
    assert set(s3_provenance["inputs"]) == set(local_provenance["inputs"])  # lake files (their bytes name the run)
    assert any(rel.startswith(f"landing/{PROJECT}/scans/2018-07-15_") for rel in s3_provenance["sources"])


def test_daemon_sensor_picks_up_an_uploaded_scan_and_the_webserver_shows_its_run(deployment):
    services = deployment["services"]
    sensor = "tiny_bridge_scan_upload_sensor"
    with _instance(deployment) as instance:

        def ticked():
            states = instance.all_instigator_state(instigator_type=InstigatorType.SENSOR)
            return any(s.name == sensor and s.instigator_data and s.instigator_data.cursor for s in states)

        _poll("the upload sensor's first tick", ticked, 120, services=services)
        # upload to the bucket's landing prefix (one PUT: the object appears whole)
        upload = deployment["base"] / "upload"
        (upload / "scans").mkdir(parents=True)
        scan = _add_date(upload, UPLOADED, seed=22)
        with _env(deployment["env"]):
            Lake(LAKE_URL).storage.put_file(scan, f"landing/{PROJECT}/scans/{scan.name}")

        def date_run():
            runs = instance.get_runs(filters=dg.RunsFilter(tags={"dagster/partition": UPLOADED}))
            ended = [r for r in runs if r.is_finished]
            return ended[0] if ended else None

        run = _poll(f"a run of {UPLOADED}", date_run, 240, every=2, services=services)
        assert run.status == dg.DagsterRunStatus.SUCCESS
        assert run.tags.get("dagster/sensor_name") == sensor
    port = deployment["web_port"]
    _poll("the webserver", lambda: webserver_up(port), 120, services=services)
    shown = graphql(port, f'{{ runOrError(runId: "{run.run_id}") {{ ... on Run {{ status tags {{ key value }} }} }} }}')
    assert shown["runOrError"]["status"] == "SUCCESS"
    status = graphql(
        port,
        '{ assetNodeOrError(assetKey: {path: ["tiny_bridge", "raw_poc"]}) { ... on AssetNode { assetPartitionStatuses '
        "{ ... on DefaultPartitionStatuses { materializedPartitions } } } } }",
    )["assetNodeOrError"]["assetPartitionStatuses"]
    assert UPLOADED in status["materializedPartitions"]
    with _env(deployment["env"]):
        rows = Lake(LAKE_URL).read_lineage()
    assert set(rows[(rows["project"] == PROJECT) & (rows["asset"] == "raw_poc")]["partition"]) == {
        "2018-07-01",
        "2018-07-15",
        UPLOADED,
    }


def test_backfill_survives_the_daemon_killed_and_restarted_each_date_computed_once(deployment):
    services, daemon = deployment["services"], deployment["daemon"]
    rc, out, err = _cli(["backfill", BACKFILLED, "--submit", "--parallel", "2", "--no-report"], deployment["env"])
    assert rc == 0, err
    assert "3 scan dates for the daemon, 2 at once" in out
    backfill_id = out.split()[1]
    with _instance(deployment) as instance:

        def a_date_started():
            runs = instance.get_runs(filters=dg.RunsFilter(tags={"dagster/backfill": backfill_id}))
            return any(r.tags.get("dagster/partition") and r.status == dg.DagsterRunStatus.STARTED for r in runs)

        _poll("a date run of the backfill started", a_date_started, 180, services=services)
        daemon.stop(kill=True)  # SIGKILL, mid-backfill
        restarted = servers.start_service(
            "daemon-restarted",
            ["dagster-daemon", "run", "-w", str(deployment["workspace"])],
            deployment["process_env"],
            deployment["base"],
            REPO,
        )
        services[services.index(daemon)] = restarted
        from progress_pipeline.orchestration.backfills import wait_for_backfill

        outcome = wait_for_backfill(instance, backfill_id, BACKFILL_DATES, timeout_seconds=300)
    assert outcome.status == "COMPLETED_SUCCESS", restarted.tail()
    assert outcome.dates == dict.fromkeys(BACKFILL_DATES, "SUCCESS")
    assert outcome.runs_per_date == dict.fromkeys(BACKFILL_DATES, 1)
    assert outcome.rollups == "SUCCESS"
    with _env(deployment["env"]):
        rows = Lake(LAKE_URL).read_lineage()
    mine = rows[rows["project"] == BACKFILLED]
    computed = mine[mine["asset"] == "as_built_cloud"]["partition"].value_counts().to_dict()
    assert computed == dict.fromkeys(BACKFILL_DATES, 1)


def test_dagster_definitions_validate_with_the_deploy_instance(deployment):
    """`dagster definitions validate` loads the code location against deploy/dagster.yaml on the live PostgreSQL
    and the bucket's lake (both projects' assets, sensors and jobs)."""
    import subprocess
    import sys

    result = subprocess.run(
        [str(Path(sys.executable).with_name("dagster")), "definitions", "validate"]
        + ["-m", "progress_pipeline.orchestration.definitions", "-a", "defs"],
        env=deployment["process_env"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert "Validation successful" in result.stdout + result.stderr
