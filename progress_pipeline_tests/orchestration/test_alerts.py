"""Alerts against a real HTTP server and a real SMTP server (aiosmtpd) on 127.0.0.1, started by the test: one
alert per failed run (its failed check named in it), one per successful run with a failed ERROR check, none for
warnings unless asked, never twice for a run; the project's [monitoring] recipients added; a dead webhook is
recorded on the run, not raised."""

from __future__ import annotations

import json
import socket
import threading
import types
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import dagster as dg
import pytest
from aiosmtpd.controller import Controller

from progress_pipeline.orchestration import alerts
from progress_pipeline.orchestration.resources import LakeResource
from progress_pipeline.orchestration.sensors import TAG_PROJECT

PROJECT = "toy-bridge"
KEY = dg.AssetKey(["toy_bridge", "registration"])


@pytest.fixture
def webhook():
    """A local webhook: every POST's JSON body, in order."""
    received: list[dict] = []

    class Handler(BaseHTTPRequestHandler):
        def do_POST(self):
            received.append(json.loads(self.rfile.read(int(self.headers["Content-Length"]))))
            self.send_response(204)
            self.end_headers()

        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/hook", received
    server.shutdown()
    server.server_close()


@pytest.fixture
def smtp():
    """A local SMTP server: (envelope recipients, message text) of every mail."""
    mails: list[tuple[list[str], str]] = []

    class Handler:
        async def handle_DATA(self, server, session, envelope):  # noqa: N802 - the name aiosmtpd calls
            mails.append((list(envelope.rcpt_tos), envelope.content.decode()))
            return "250 OK"

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    controller = Controller(Handler(), hostname="127.0.0.1", port=port)
    controller.start()
    yield f"127.0.0.1:{port}", mails
    controller.stop()


@dg.asset(
    key=KEY,
    check_specs=[dg.AssetCheckSpec("registration_quality", asset=KEY)],
    config_schema={"outcome": str},
)
def registration(context):
    outcome = context.op_execution_context.op_config["outcome"]
    severity = dg.AssetCheckSeverity.WARN if outcome == "warn" else dg.AssetCheckSeverity.ERROR
    check = dg.AssetCheckResult(
        passed=outcome == "ok", severity=severity, description=f"RMSE 0.080 m above 0.050 m ({outcome})"
    )
    if outcome == "refused":
        yield check
        raise dg.Failure("scan date 2018-07-20: only 28 virtual points matched (need 500)")
    yield dg.Output(1)
    yield check


JOB = dg.Definitions(
    assets=[registration], jobs=[dg.define_asset_job("toy_bridge_scan_dates_job", tags={TAG_PROJECT: PROJECT})]
).resolve_job_def("toy_bridge_scan_dates_job")
SENSOR = alerts.alert_sensor([types.SimpleNamespace(prefix="toy_bridge", project=PROJECT)], minimum_interval_seconds=1)


def run(instance, outcome: str) -> str:
    config = {"ops": {"toy_bridge__registration": {"config": {"outcome": outcome}}}}
    return JOB.execute_in_process(instance=instance, raise_on_error=False, run_config=config).run_id


def tick(instance, lake_root, cursor):
    context = dg.build_sensor_context(
        instance=instance, cursor=cursor, resources={"lake": LakeResource(root=lake_root)}
    )
    return SENSOR(context).cursor


@pytest.fixture
def configured(monkeypatch, webhook, smtp, tmp_path):
    url, _ = webhook
    server, _ = smtp
    monkeypatch.setenv("PROGRESS_PIPELINE_ALERT_WEBHOOK", url)
    monkeypatch.setenv("PROGRESS_PIPELINE_ALERT_EMAIL", "ops@example.org")
    monkeypatch.setenv("PROGRESS_PIPELINE_SMTP", server)
    monkeypatch.setenv("PROGRESS_PIPELINE_UI_URL", "http://127.0.0.1:3000")
    landing = tmp_path / "lake" / "landing" / PROJECT
    landing.mkdir(parents=True)
    (landing / "project.toml").write_text(
        f'name = "{PROJECT}"\n[monitoring]\nalert_email = ["site.lead@example.org"]\n'
    )
    return str(tmp_path / "lake")


def test_a_failed_run_alerts_once_by_webhook_and_mail_naming_its_failed_check(configured, webhook, smtp):
    _, posts = webhook
    _, mails = smtp
    with dg.instance_for_test() as instance:
        cursor = tick(instance, configured, None)  # first tick: history is not alerted
        run_id = run(instance, "refused")
        cursor = tick(instance, configured, cursor)
        cursor = tick(instance, configured, cursor)  # nothing twice
        assert instance.get_run_by_id(run_id).tags[alerts.TAG_ALERT] == "sent"
    assert len(posts) == 1 and len(mails) == 1
    post = posts[0]
    assert post["project"] == PROJECT and post["run_id"] == run_id and post["status"] == "failed"
    assert post["reason"] == "scan date 2018-07-20: only 28 virtual points matched (need 500)"
    assert post["failed_checks"] == [
        "toy_bridge/registration registration_quality: RMSE 0.080 m above 0.050 m (refused)"
    ]
    assert post["url"] == f"http://127.0.0.1:3000/runs/{run_id}" and post["text"].startswith("[progress_pipeline] ")
    recipients, text = mails[0]
    assert sorted(recipients) == ["ops@example.org", "site.lead@example.org"]  # env + project.toml [monitoring]
    assert "Subject: [progress_pipeline] toy-bridge: failed: scan date 2018-07-20" in text


def test_a_failed_error_check_in_a_successful_run_alerts_warnings_only_when_asked(configured, webhook, monkeypatch):
    _, posts = webhook
    with dg.instance_for_test() as instance:
        cursor = tick(instance, configured, None)
        run(instance, "ok")
        run(instance, "warn")
        cursor = tick(instance, configured, cursor)
        assert posts == []  # a passed check and a warning: nothing sent
        error = run(instance, "error")
        cursor = tick(instance, configured, cursor)
        assert [(p["run_id"], p["status"]) for p in posts] == [(error, "check failed")]
        monkeypatch.setenv("PROGRESS_PIPELINE_ALERT_WARNINGS", "1")
        warn = run(instance, "warn")
        tick(instance, configured, cursor)
        assert [p["run_id"] for p in posts] == [error, warn]


def test_an_unreachable_webhook_is_recorded_on_the_run(configured, monkeypatch):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        dead = s.getsockname()[1]  # closed again: nothing listens there
    monkeypatch.setenv("PROGRESS_PIPELINE_ALERT_WEBHOOK", f"http://127.0.0.1:{dead}/hook")
    monkeypatch.delenv("PROGRESS_PIPELINE_ALERT_EMAIL")
    (Path(configured) / "landing" / PROJECT / "project.toml").write_text(f'name = "{PROJECT}"\n')
    with dg.instance_for_test() as instance:
        cursor = tick(instance, configured, None)
        run_id = run(instance, "refused")
        tick(instance, configured, cursor)
        tag = instance.get_run_by_id(run_id).tags[alerts.TAG_ALERT]
    assert tag.startswith(f"webhook http://127.0.0.1:{dead}/hook:") and "refused" in tag.lower()


def test_destinations_from_the_environment_and_project():
    monitoring = types.SimpleNamespace(alert_webhook="https://hooks.example.org/x", alert_email=("a@example.org",))
    env = {
        "PROGRESS_PIPELINE_ALERT_WEBHOOK": "https://hooks.example.org/ops",
        "PROGRESS_PIPELINE_ALERT_EMAIL": "ops@example.org, a@example.org",
        "PROGRESS_PIPELINE_SMTP": "mail.example.org:587",
        "PROGRESS_PIPELINE_SMTP_USER": "bot",
    }
    to = alerts.Destinations.from_env(env, monitoring)
    assert to.webhooks == ("https://hooks.example.org/ops", "https://hooks.example.org/x")
    assert to.emails == ("ops@example.org", "a@example.org")
    assert (to.smtp_host, to.smtp_port, to.smtp_user) == ("mail.example.org", 587, "bot")
    assert not alerts.Destinations.from_env({})
