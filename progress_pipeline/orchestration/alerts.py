"""Alerts: a failed run, or a run whose asset check failed with ERROR severity, is sent once to a webhook
and/or by e-mail, by the sensor ``progress_pipeline_alerts`` (running by default; the daemon runs sensors).

One alert per run: a date whose registration was refused fails its run *and* its ``registration_quality``
check; ops staff get one message naming both. Failed WARN checks (low coverage confidence, an overdue scan)
show in the UI; with ``PROGRESS_PIPELINE_ALERT_WARNINGS=1`` they are sent too. A cancelled run sends nothing.
An alerted run gets the tag ``progress_pipeline/alert`` (``sent`` or the delivery error), so the run page says
whether it went out; a delivery is tried once. A date that fails again for the same reason (the upload
sensor's retry, a re-execution) is not alerted again until a run of it succeeds (tag ``repeat``): the cursor
keeps the last alert per failing date.

Where alerts go (environment of the daemon; a project's ``[monitoring]`` table in project.toml adds its own):

=================================  =====================================================================
``PROGRESS_PIPELINE_ALERT_WEBHOOK``  URL; each alert is POSTed as JSON (``text`` first, so a Slack or Teams
                                   incoming webhook shows it as it is), with project, run, job, partition,
                                   failed checks and a link to the run
``PROGRESS_PIPELINE_ALERT_EMAIL``    comma-separated addresses
``PROGRESS_PIPELINE_SMTP``           ``host[:port]`` of the mail server (default ``localhost:25``)
``PROGRESS_PIPELINE_SMTP_USER``,     a login, after STARTTLS, when set
``PROGRESS_PIPELINE_SMTP_PASSWORD``
``PROGRESS_PIPELINE_ALERT_FROM``     sender (default ``progress-pipeline@<host name>``)
``PROGRESS_PIPELINE_UI_URL``         the UI's address for links (default ``http://127.0.0.1:3000``)
=================================  =====================================================================
"""

from __future__ import annotations

import dataclasses
import json
import os
import smtplib
import socket
import time
import urllib.request
from collections.abc import Mapping, Sequence
from email.message import EmailMessage

import dagster as dg
from dagster import DagsterEventType

from .checks import monitoring_of
from .resources import LakeResource
from .sensors import TAG_PROJECT

SENSOR_NAME = "progress_pipeline_alerts"
TAG_ALERT = "progress_pipeline/alert"
ENV = "PROGRESS_PIPELINE_"
RECORDS_PER_TICK = 200
TIMEOUT_SECONDS = 10


@dataclasses.dataclass(frozen=True)
class Alert:
    project: str
    run_id: str
    job: str
    partition: str | None
    status: str  # "failed" or "check failed"
    reason: str  # one line
    failed_checks: tuple[str, ...]  # "asset check: summary"
    url: str

    @property
    def subject(self) -> str:
        where = f" {self.partition}" if self.partition else ""
        return f"[progress_pipeline] {self.project}{where}: {self.status}: {self.reason}"[:300]

    @property
    def text(self) -> str:
        lines = [self.subject, f"run {self.run_id} of {self.job}: {self.url}"]
        lines += [f"check failed: {c}" for c in self.failed_checks]
        return "\n".join(lines)

    def payload(self) -> dict:
        return {"text": self.text, **dataclasses.asdict(self), "failed_checks": list(self.failed_checks)}


@dataclasses.dataclass(frozen=True)
class Destinations:
    webhooks: tuple[str, ...] = ()
    emails: tuple[str, ...] = ()
    smtp_host: str = "localhost"
    smtp_port: int = 25
    smtp_user: str = ""
    smtp_password: str = ""
    sender: str = ""

    @classmethod
    def from_env(cls, env: Mapping[str, str], monitoring=None) -> Destinations:
        """The daemon's environment, plus the project's ``[monitoring]`` recipients."""
        webhooks = [w for w in [env.get(ENV + "ALERT_WEBHOOK", "")] if w]
        emails = [a.strip() for a in env.get(ENV + "ALERT_EMAIL", "").split(",") if a.strip()]
        if monitoring is not None:
            webhooks += [monitoring.alert_webhook] if monitoring.alert_webhook else []
            emails += list(monitoring.alert_email)
        host, _, port = env.get(ENV + "SMTP", "localhost:25").partition(":")
        return cls(
            tuple(dict.fromkeys(webhooks)),
            tuple(dict.fromkeys(emails)),
            host or "localhost",
            int(port or 25),
            env.get(ENV + "SMTP_USER", ""),
            env.get(ENV + "SMTP_PASSWORD", ""),
            env.get(ENV + "ALERT_FROM", "") or f"progress-pipeline@{socket.gethostname()}",
        )

    def __bool__(self) -> bool:
        return bool(self.webhooks or self.emails)


def send(alert: Alert, to: Destinations) -> list[str]:
    """Deliver ``alert`` to every destination; the errors (one line each), empty when all went out."""
    errors = []
    for url in to.webhooks:
        request = urllib.request.Request(
            url, data=json.dumps(alert.payload()).encode(), headers={"Content-Type": "application/json"}
        )
        try:
            with urllib.request.urlopen(request, timeout=TIMEOUT_SECONDS) as response:
                response.read()
        except (OSError, ValueError) as err:  # URLError and HTTPError are OSErrors
            errors.append(f"webhook {url}: {err}")
    if to.emails:
        message = EmailMessage()
        message["Subject"], message["From"], message["To"] = alert.subject, to.sender, ", ".join(to.emails)
        message.set_content(alert.text + "\n")
        try:
            with smtplib.SMTP(to.smtp_host, to.smtp_port, timeout=TIMEOUT_SECONDS) as smtp:
                if to.smtp_user:
                    smtp.starttls()
                    smtp.login(to.smtp_user, to.smtp_password)
                smtp.send_message(message)
        except (OSError, smtplib.SMTPException) as err:
            errors.append(f"e-mail via {to.smtp_host}:{to.smtp_port}: {err}")
    return [" ".join(e.split()) for e in errors]


def project_of(run: dg.DagsterRun, prefixes: Mapping[str, str]) -> str | None:
    """The project a run belongs to (``prefixes``: asset key prefix -> project), by tag or by its assets."""
    if run.tags.get(TAG_PROJECT) in prefixes.values():
        return run.tags[TAG_PROJECT]
    for key in run.asset_selection or ():
        if key.path[0] in prefixes:
            return prefixes[key.path[0]]
    for prefix, project in prefixes.items():
        if run.job_name.startswith(prefix + "_"):
            return project
    return None


def _failed_checks(instance: dg.DagsterInstance, run_id: str, warnings: bool) -> list[str]:
    out = []
    for entry in instance.all_logs(run_id, of_type=DagsterEventType.ASSET_CHECK_EVALUATION):
        evaluation = entry.dagster_event.event_specific_data
        if evaluation.passed or (evaluation.severity != dg.AssetCheckSeverity.ERROR and not warnings):
            continue
        summary = evaluation.description or ""
        out.append(f"{evaluation.asset_key.to_user_string()} {evaluation.check_name}: {summary}".strip())
    return out


def alert_for_run(
    instance: dg.DagsterInstance, run: dg.DagsterRun, project: str, ui_url: str, warnings: bool = False
) -> Alert | None:
    """The alert a finished run calls for, if any."""
    from .runner import first_failure

    checks = _failed_checks(instance, run.run_id, warnings)
    if run.status == dg.DagsterRunStatus.FAILURE:
        events = [e.dagster_event for e in instance.all_logs(run.run_id) if e.dagster_event]
        reason = first_failure(events)
        if reason.startswith("the run failed before"):
            failure = [e.message for e in instance.all_logs(run.run_id, of_type=DagsterEventType.RUN_FAILURE)]
            reason = " ".join((failure[-1] if failure else "the run failed").split())
        status = "failed"
    elif run.status == dg.DagsterRunStatus.SUCCESS and checks:
        reason, status = f"{len(checks)} check(s) failed", "check failed"
    else:
        return None
    return Alert(
        project,
        run.run_id,
        run.job_name,
        run.tags.get("dagster/partition"),
        status,
        reason,
        tuple(checks),
        f"{ui_url.rstrip('/')}/runs/{run.run_id}",
    )


def alert_sensor(projects: Sequence, minimum_interval_seconds: int = 30) -> dg.SensorDefinition:
    """``projects``: the code location's ``ProjectAssets``."""
    prefixes = {pa.prefix: pa.project for pa in projects}

    @dg.sensor(
        name=SENSOR_NAME,
        minimum_interval_seconds=minimum_interval_seconds,
        default_status=dg.DefaultSensorStatus.RUNNING,
        description="Sends one alert per failed run, or per run with a failed ERROR check, to the webhook and e-mail "
        "addresses of $PROGRESS_PIPELINE_ALERT_WEBHOOK / _EMAIL and project.toml [monitoring].",
    )
    def alerts(context: dg.SensorEvaluationContext, lake: LakeResource):
        if not context.cursor:  # first tick: what ended before the sensor ran is history
            return dg.SensorResult(
                cursor=json.dumps({"since": time.time()}), skip_reason="started: alerting from now on"
            )
        state = json.loads(context.cursor)
        since, failing = state["since"], state.get("failing", {})  # "project|date" -> what was alerted
        import datetime as dt

        records = context.instance.get_run_records(
            filters=dg.RunsFilter(
                statuses=[dg.DagsterRunStatus.FAILURE, dg.DagsterRunStatus.SUCCESS],
                updated_after=dt.datetime.fromtimestamp(since, tz=dt.timezone.utc),
            ),
            limit=RECORDS_PER_TICK,
            order_by="update_timestamp",
            ascending=True,
        )
        env = os.environ
        ui_url = env.get(ENV + "UI_URL", "http://127.0.0.1:3000")
        warnings = env.get(ENV + "ALERT_WARNINGS", "") in ("1", "true", "yes")
        sent = []
        for record in records:
            run = record.dagster_run
            since = max(since, record.update_timestamp.timestamp())
            project = project_of(run, prefixes)
            if project is None or TAG_ALERT in run.tags:
                continue
            alert = alert_for_run(context.instance, run, project, ui_url, warnings)
            date = f"{project}|{run.tags['dagster/partition']}" if "dagster/partition" in run.tags else None
            if alert is None:
                if date and run.status == dg.DagsterRunStatus.SUCCESS:
                    failing.pop(date, None)
                continue
            said = f"{alert.status}: {alert.reason} {' '.join(alert.failed_checks)}"
            if date and failing.get(date) == said:
                context.instance.add_run_tags(run.run_id, {TAG_ALERT: "repeat"})
                continue
            if date:
                failing[date] = said
            to = Destinations.from_env(env, monitoring_of(lake.lake, project))
            errors = send(alert, to) if to else ["no destination configured"]
            for error in errors:
                context.log.warning(f"alert for run {run.run_id}: {error}")
            context.instance.add_run_tags(run.run_id, {TAG_ALERT: "sent" if not errors else "; ".join(errors)[:200]})
            sent.append(alert.subject)
        cursor = json.dumps({"since": since, "failing": failing})
        if sent:
            context.log.info("\n".join(sent))
        return dg.SensorResult(cursor=cursor, skip_reason=None if sent else "no failed run or check")

    return alerts
