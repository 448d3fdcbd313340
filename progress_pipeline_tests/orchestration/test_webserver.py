"""Backfill from the command line into a temp DAGSTER_HOME, then the real dagster-webserver on a free loopback
port against it: assets, partitions and per-partition failures through GraphQL; clean shutdown."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import dagster as dg
import numpy as np
import pytest

from progress_pipeline.io.scans import write_las
from progress_pipeline.tools.cli import main
from progress_pipeline_tests.builders import GEOREF, make_project
from progress_pipeline_tests.dagster_servers import graphql
from progress_pipeline_tests.servers import free_port

REPO = Path(__file__).resolve().parents[2]
GOOD, BAD = "2018-07-01", "2018-07-20"


@pytest.fixture(scope="module")
def backfilled(tmp_path_factory):
    """A historical project (one good date, one whose scan misses the design) backfilled by the CLI."""
    base = tmp_path_factory.mktemp("web")
    root = make_project(base / "tiny")
    for f in (root / "scans").glob("2018-07-15_*"):
        f.unlink()  # one good date is enough here (keeps the test fast)
    write_las(
        root / "scans" / f"{BAD}.las",
        np.random.default_rng(0).uniform(0, 10, (5000, 3)),
        GEOREF[:3, 3] + [9000.0, 0, 0],
    )
    home, lake = base / "dagster_home", base / "lake"
    home.mkdir()
    (home / "dagster.yaml").write_text("telemetry:\n  enabled: false\n")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DAGSTER_HOME", str(home))
        import io
        from contextlib import redirect_stderr, redirect_stdout

        out, err = io.StringIO(), io.StringIO()
        with redirect_stdout(out), redirect_stderr(err):
            rc = main(["backfill", str(root), "--lake", str(lake)])
    return home, lake, rc, out.getvalue(), err.getvalue()


def test_cli_backfill_reports_each_date_and_fails_with_one_line(backfilled, monkeypatch):
    home, _, rc, out, err = backfilled
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and BAD in err and f"{BAD}.las" in err
    assert f"{GOOD}  ok" in out and f"{BAD}  FAILED" in out and "roll-ups  ok" in out
    monkeypatch.setenv("DAGSTER_HOME", str(home))
    with dg.DagsterInstance.get() as instance:
        by_partition = {
            r.tags.get("dagster/partition"): r.status for r in instance.get_runs() if r.tags.get("dagster/partition")
        }
    assert by_partition == {GOOD: dg.DagsterRunStatus.SUCCESS, BAD: dg.DagsterRunStatus.FAILURE}


def _group_members(pgid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if os.getpgid(int(entry.name)) == pgid:
                    out.append(int(entry.name))
            except (ProcessLookupError, PermissionError):
                pass
    return out


def test_webserver_shows_assets_partitions_and_failures_then_stops_cleanly(backfilled, tmp_path):
    home, lake, *_ = backfilled
    port = free_port()
    env = {**os.environ, "DAGSTER_HOME": str(home), "PROGRESS_PIPELINE_LAKE": str(lake)}
    webserver = Path(sys.executable).with_name("dagster-webserver")
    log = open(tmp_path / "webserver.log", "w")  # noqa: SIM115 - closed in the finally below
    proc = subprocess.Popen(
        [str(webserver), "-h", "127.0.0.1", "-p", str(port), "-w", "workspace.yaml"],
        cwd=REPO,
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 90
        while True:
            assert proc.poll() is None, (tmp_path / "webserver.log").read_text()[-3000:]
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/server_info", timeout=2) as resp:
                    if resp.status == 200:
                        break
            except OSError:
                pass
            assert time.monotonic() < deadline, "webserver did not come up in 90 s"
            time.sleep(0.5)
        nodes = graphql(
            port,
            "{ assetNodes { assetKey { path } groupName isPartitioned partitionKeys partitionDefinition { name } } }",
        )["assetNodes"]
        by_key = {"/".join(n["assetKey"]["path"]): n for n in nodes}
        assert len(by_key) == 15 and {n["groupName"] for n in nodes} == {"tiny_bridge"}
        raw = by_key["tiny_bridge/raw_poc"]
        assert raw["isPartitioned"] and raw["partitionDefinition"]["name"] == "tiny_bridge_scan_dates"
        assert raw["partitionKeys"] == [GOOD, BAD]
        assert not by_key["tiny_bridge/poc_table"]["isPartitioned"]
        status = graphql(
            port,
            '{ assetNodeOrError(assetKey: {path: ["tiny_bridge", "as_built_cloud"]}) { ... on AssetNode { assetPartitionStatuses { ... on DefaultPartitionStatuses { materializedPartitions failedPartitions } } } } }',
        )["assetNodeOrError"]["assetPartitionStatuses"]
        assert status == {"materializedPartitions": [GOOD], "failedPartitions": [BAD]}
        sensors = graphql(
            port,
            '{ sensorsOrError(repositorySelector: {repositoryName: "__repository__", repositoryLocationName: "progress_pipeline"}) { ... on Sensors { results { name sensorState { status } } } } }',
        )["sensorsOrError"]["results"]
        assert {s["name"]: s["sensorState"]["status"] for s in sensors} == {
            "tiny_bridge_scan_upload_sensor": "RUNNING",
            "progress_pipeline_rollups": "RUNNING",
            "progress_pipeline_alerts": "RUNNING",
        }
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
            pytest.fail("webserver did not stop on SIGTERM within 30 s")
        finally:
            log.close()
        deadline = time.monotonic() + 15
        while _group_members(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        stray = _group_members(proc.pid)
        if stray:
            os.killpg(proc.pid, signal.SIGKILL)
        assert not stray, f"stray processes after shutdown: {stray}"
