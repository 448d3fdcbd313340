"""Acceptance of issue 17, end to end through the real Dagster services: the shipped instance configuration,
`progress-pipeline run` on the tiny project first, then dagster-webserver and dagster-daemon on 127.0.0.1 and
GraphQL: every date partition materialized, every run under a job name of the project. A new scan copied into
landing: exactly one date run and one run of each roll-up follow. A broken scan: its partition red, its
registration_quality check failed, poc_table's dates_missing lists it, the local webhook receives one alert
(the upload sensor's retry fails for the same reason and is not alerted again).
Headless Chromium takes the README's screenshots of what a person sees (``PROGRESS_PIPELINE_SCREENSHOTS=DIR``
keeps them there, e.g. docs/images)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
import time
import urllib.request
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest

from progress_pipeline.io.scans import write_las
from progress_pipeline.orchestration.instance import prepare_home
from progress_pipeline.orchestration.uploads import Limits
from progress_pipeline.tools.cli import main, serve_reports
from progress_pipeline_tests.builders import GEOREF, make_project
from progress_pipeline_tests.dagster_servers import graphql, start, stop, wait_for, webserver_up
from progress_pipeline_tests.servers import free_port

FIRST, NEW, BROKEN = "2018-07-01", "2018-07-15", "2018-07-20"
PREFIX = "tiny_bridge"
JOBS = {f"{PREFIX}_project_inputs_job", f"{PREFIX}_scan_dates_job", f"{PREFIX}_rollups_job"}
ROLLUPS = ("poc_table", "registration_table", "progress_report")
SENSOR_SECONDS = 2  # build_definitions' sensor_interval_seconds (the daemon still ticks at most every ~5 s)
QUIET_TICKS = 12  # s: two more daemon sensor loops, in which nothing else may be requested
WAIT = 900  # generous: the machine may be shared; on a quiet one each phase takes well under a minute
CHROMIUM = Path("/usr/bin/chromium")

RUNS = "{ runsOrError { ... on Runs { results { runId jobName status startTime tags { key value } repositoryOrigin { repositoryLocationName } } } } }"
PARTITIONS = """query($path: [String!]!) { assetNodeOrError(assetKey: {path: $path}) { ... on AssetNode {
  assetPartitionStatuses { ... on DefaultPartitionStatuses { materializedPartitions failedPartitions } } } } }"""
MATERIALIZATIONS = """query($path: [String!]!) { assetOrError(assetKey: {path: $path}) { ... on Asset {
  assetMaterializations(limit: 50) { runId metadataEntries { label ... on TextMetadataEntry { text }
  ... on MarkdownMetadataEntry { mdStr } } } } } }"""
CHECK = """query($path: [String!]!, $name: String!, $partition: String) {
  assetCheckExecutions(assetKey: {path: $path}, checkName: $name, limit: 5, partition: $partition) {
  runId status partition evaluation { severity } } }"""


class Webhook:
    """A local webhook receiver: the JSON bodies POSTed to it."""

    def __init__(self):
        import json

        received = self.received = []

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):
                received.append(json.loads(self.rfile.read(int(self.headers["Content-Length"]))))
                self.send_response(204)
                self.end_headers()

            def log_message(self, *args):
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/alerts"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self):
        self.server.shutdown()
        self.server.server_close()


def runs(port: int) -> list[dict]:
    """The instance's runs, less the hourly lake checks' (``<project>_lake_checks_schedule``, which may fire in
    the middle of the test; they materialize nothing and trigger nothing)."""
    out = [r for r in graphql(port, RUNS)["runsOrError"]["results"] if not r["jobName"].endswith("_lake_checks_job")]
    for r in out:
        r["tags"] = {t["key"]: t["value"] for t in r["tags"]}
    return out


def partitions(port: int, asset: str) -> dict:
    node = graphql(port, PARTITIONS, {"path": [PREFIX, asset]})["assetNodeOrError"]
    return node["assetPartitionStatuses"]


def materializations(port: int, asset: str) -> list[dict]:
    return graphql(port, MATERIALIZATIONS, {"path": [PREFIX, asset]})["assetOrError"]["assetMaterializations"]


def metadata_text(materialization: dict, label: str) -> str:
    return next(e["text"] for e in materialization["metadataEntries"] if e["label"] == label)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The tiny project run by the CLI into a lake and the shipped instance, then the webserver and daemon."""
    started = time.monotonic()
    base = tmp_path_factory.mktemp("ui")
    root = make_project(base / "tiny")
    held_back = base / "new_scan"
    held_back.mkdir()
    for f in (root / "scans").glob(f"{NEW}_*"):  # uploaded later, as a new scan
        shutil.move(f, held_back / f.name)
    lake, home = base / "lake", prepare_home(base / "dagster_home")  # the shipped dagster.yaml
    hook = Webhook()
    report_port = free_port()
    reports = serve_reports(lake, "127.0.0.1", report_port)  # as `progress-pipeline ui` runs it
    env = {
        **os.environ,
        "DAGSTER_HOME": str(home),
        "PROGRESS_PIPELINE_LAKE": str(lake),
        "PROGRESS_PIPELINE_ALERT_WEBHOOK": hook.url,
        "PROGRESS_PIPELINE_REPORT_URL": f"http://127.0.0.1:{report_port}",
    }
    patch = pytest.MonkeyPatch()
    patch.setenv("DAGSTER_HOME", str(home))
    try:
        assert main(["run", str(root), "--lake", str(lake)]) == 0
    finally:
        patch.undo()
    cli_seconds = time.monotonic() - started
    # the code location as workspace.yaml has it, with the test's sensor interval
    (base / "location.py").write_text(
        "from progress_pipeline.orchestration.definitions import build_definitions\n"
        f"defs = build_definitions(sensor_interval_seconds={SENSOR_SECONDS})\n"
    )
    (base / "workspace.yaml").write_text(
        "load_from:\n  - python_file:\n      relative_path: location.py\n      attribute: defs\n"
        "      location_name: progress_pipeline\n"
    )
    port = free_port()
    bin_dir = Path(sys.executable).parent
    web_log, daemon_log = base / "webserver.log", base / "daemon.log"
    workspace = str(base / "workspace.yaml")
    web = start(
        [str(bin_dir / "dagster-webserver"), "-h", "127.0.0.1", "-p", str(port), "-w", workspace], web_log, env, home
    )
    daemon = start([str(bin_dir / "dagster-daemon"), "run", "-w", workspace], daemon_log, env, home)
    alive = ((web, web_log), (daemon, daemon_log))
    try:
        wait_for(lambda: webserver_up(port), WAIT, "the webserver", alive=alive)
        yield {
            "port": port, "lake": lake, "home": home, "held_back": held_back, "hook": hook, "alive": alive,
            "started": started, "cli_seconds": cli_seconds, "base": base,
        }  # fmt: skip
    finally:
        strays = [stop(web), stop(daemon)]
        hook.close()
        reports.shutdown()
        reports.server_close()
        print(f"\nUI end to end: {time.monotonic() - started:.0f} s (CLI run {cli_seconds:.0f} s)")
        assert strays == [[], []], f"processes left after SIGTERM: {strays}"


def _upload_sensor_ticked(port: int) -> bool:
    query = """{ sensorOrError(sensorSelector: {repositoryName: "__repository__", repositoryLocationName:
      "progress_pipeline", sensorName: "tiny_bridge_scan_upload_sensor"}) { ... on Sensor { sensorState {
      ticks(limit: 1) { status } } } } }"""
    ticks = graphql(port, query)["sensorOrError"]["sensorState"]["ticks"]
    return bool(ticks) and ticks[0]["status"] in ("SKIPPED", "SUCCESS")  # ended: its listing is taken


def test_the_command_lines_runs_show_in_the_ui_under_the_projects_jobs(site):
    port = site["port"]
    for asset in ("as_built_cloud", "registration", "raw_poc", "labelled_cloud"):
        assert partitions(port, asset) == {"materializedPartitions": [FIRST], "failedPartitions": []}, asset
    for asset in ROLLUPS:
        assert len(materializations(port, asset)) == 1, asset
    seen = runs(port)
    assert {r["jobName"] for r in seen} == JOBS and len(seen) == 3  # inputs, the one date, the roll-ups
    assert all(r["status"] == "SUCCESS" for r in seen)
    assert {r["repositoryOrigin"]["repositoryLocationName"] for r in seen} == {"progress_pipeline"}  # re-executable


def test_a_new_scan_gives_one_date_run_then_one_run_of_each_roll_up(site):
    port, alive = site["port"], site["alive"]
    wait_for(lambda: _upload_sensor_ticked(port), WAIT, "the upload sensor's first tick", alive=alive)
    before = {r["runId"] for r in runs(port)}
    scans = site["lake"] / "landing" / "tiny-bridge" / "scans"
    for f in sorted(site["held_back"].iterdir()):
        shutil.copy(f, scans / f.name)

    def settled():
        new = [r for r in runs(port) if r["runId"] not in before]
        done = [r for r in new if r["jobName"] == f"{PREFIX}_rollups_job" and r["status"] == "SUCCESS"]
        return new if done and all(r["status"] in ("SUCCESS", "FAILURE") for r in new) else None

    wait_for(settled, WAIT, f"the {NEW} date run and the roll-ups", alive=alive)
    time.sleep(QUIET_TICKS)  # a few more sensor ticks: nothing else may follow
    new = [r for r in runs(port) if r["runId"] not in before]
    dated = [r for r in new if r["tags"].get("dagster/partition") == NEW]
    rollups = [r for r in new if r["jobName"] == f"{PREFIX}_rollups_job"]
    assert len(dated) == 1 and dated[0]["status"] == "SUCCESS", new
    assert len(rollups) == 1 and len(new) == 2, new
    # the sensors' runs are runs of the project's named jobs (re-executable from the UI), not an anonymous job
    assert dated[0]["jobName"] == f"{PREFIX}_scan_dates_job" and dated[0]["tags"]["dagster/sensor_name"]
    assert rollups[0]["tags"]["dagster/sensor_name"] == "progress_pipeline_rollups"
    assert float(rollups[0]["startTime"]) >= float(dated[0]["startTime"])
    for asset in ROLLUPS:  # each roll-up once more, in the roll-ups run
        latest = materializations(port, asset)
        assert len(latest) == 2 and latest[0]["runId"] == rollups[0]["runId"], asset
    # the roll-up's page leads with its pictures, linked from the report server (short: the UI shows them in place)
    entries = materializations(port, "poc_table")[0]["metadataEntries"]
    assert [e["label"] for e in entries][:4] == ["heat_map", "difference_map", "s_curve", "poc_by_date"]
    heat_map = entries[0]["mdStr"]
    assert len(heat_map) < 1000 and heat_map.startswith("![POC heat map](http://127.0.0.1:")
    with urllib.request.urlopen(heat_map[heat_map.index("(") + 1 : -1], timeout=10) as resp:
        assert resp.read()[:4] == b"\x89PNG"
    assert partitions(port, "raw_poc")["materializedPartitions"] == [FIRST, NEW]
    assert site["hook"].received == []  # nothing failed: no alert


def test_a_broken_scan_turns_red_fails_its_check_is_missing_from_the_roll_up_and_alerts_once(site):
    port, alive = site["port"], site["alive"]
    before = {r["runId"] for r in runs(port)}
    scans = site["lake"] / "landing" / "tiny-bridge" / "scans"
    write_las(  # points scattered over the site: the scan cannot be registered
        scans / f"{BROKEN}_pass1.las",
        np.random.default_rng(3).uniform([-10, -10, -1], [30, 20, 6], (60_000, 3)) @ GEOREF[:3, :3].T,
        GEOREF[:3, 3],
    )

    tries = 1 + Limits().max_retries  # the upload sensor retries a failed date (a killed worker, a full disk)

    def settled():
        new = [r for r in runs(port) if r["runId"] not in before]
        dated = [r for r in new if r["tags"].get("dagster/partition") == BROKEN]
        last = max((float(r["startTime"] or 0) for r in dated), default=0)
        done = [
            r for r in new
            if r["jobName"] == f"{PREFIX}_rollups_job" and r["status"] == "SUCCESS" and float(r["startTime"]) > last
        ]  # fmt: skip
        ended = all(r["status"] in ("SUCCESS", "FAILURE") for r in new)
        return new if len(dated) == tries and done and ended else None

    wait_for(settled, WAIT, f"the {BROKEN} date run, its retry and the roll-ups", alive=alive)
    time.sleep(QUIET_TICKS)
    new = [r for r in runs(port) if r["runId"] not in before]
    dated = sorted((r for r in new if r["tags"].get("dagster/partition") == BROKEN), key=lambda r: r["startTime"])
    assert [r["status"] for r in dated] == ["FAILURE"] * tries, new
    assert {r["jobName"] for r in dated} == {f"{PREFIX}_scan_dates_job"}  # the retry too
    failed = dated[0]
    rollups = [r for r in new if r["jobName"] == f"{PREFIX}_rollups_job"]
    assert 1 <= len(rollups) <= tries and len(new) == tries + len(rollups), new  # once per settled change
    assert partitions(port, "registration")["failedPartitions"] == [BROKEN]
    assert BROKEN not in partitions(port, "raw_poc")["materializedPartitions"]
    (check, *_) = graphql(
        port, CHECK, {"path": [PREFIX, "registration"], "name": "registration_quality", "partition": BROKEN}
    )["assetCheckExecutions"]
    assert check["status"] == "FAILED" and check["runId"] == dated[-1]["runId"]  # the newest try's
    assert check["evaluation"]["severity"] == "ERROR"
    latest = materializations(port, "poc_table")[0]
    assert metadata_text(latest, "dates_missing") == BROKEN
    assert metadata_text(latest, "dates_included") == f"{FIRST}, {NEW}"
    wait_for(lambda: site["hook"].received, 60, "the alert")
    time.sleep(QUIET_TICKS)
    (alert,) = site["hook"].received
    assert alert["run_id"] == failed["runId"] and alert["partition"] == BROKEN and alert["status"] == "failed"
    # the one line the date failed with: the gate's (no pose explains the scattered points) or the match count's
    assert "date not measured" in alert["reason"] or "match" in alert["reason"]
    assert [c.split(":")[0] for c in alert["failed_checks"]] == [f"{PREFIX}/registration registration_quality"]


@pytest.mark.skipif(not CHROMIUM.exists(), reason="Chromium not installed (setup.sh installs it)")
def test_screenshots_of_what_a_person_sees(site, tmp_path):
    """The project's asset graph, the roll-up's latest materialization (heat map first) and the registration's
    partitions (the broken date red), rendered by headless Chromium."""
    from PIL import Image

    port = site["port"]
    graphql(port, "mutation { setNuxSeen }")  # Dagster's one-time "join the community" dialog, dismissed
    pages = {
        "ui_asset_graph.png": f"/locations/progress_pipeline/asset-groups/{PREFIX}/lineage",
        "ui_poc_table.png": f"/assets/{PREFIX}/poc_table?view=events",
        "ui_registration_partitions.png": f"/assets/{PREFIX}/registration?view=partitions&partition={BROKEN}",
    }
    keep = os.environ.get("PROGRESS_PIPELINE_SCREENSHOTS")
    for name, path in pages.items():
        shot = tmp_path / name
        subprocess.run(
            [
                str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                f"--user-data-dir={tmp_path / 'profile'}", "--hide-scrollbars", "--window-size=1400,900",
                "--virtual-time-budget=20000", f"--screenshot={shot}", f"http://127.0.0.1:{port}{path}",
            ],
            check=True, capture_output=True, timeout=180,
        )  # fmt: skip
        image = Image.open(shot).convert("RGB")
        assert image.size == (1400, 900)
        colours = image.resize((140, 90)).getcolors(maxcolors=1 << 16)
        assert colours is None or len(colours) > 20, f"{name} looks blank"  # the page rendered
        if keep:
            Path(keep).mkdir(parents=True, exist_ok=True)
            small = image.resize((1050, 675), Image.LANCZOS).quantize(colors=96, method=Image.Quantize.MEDIANCUT)
            small.save(Path(keep) / name, optimize=True)
