"""The roll-up sensor ``progress_pipeline_rollups``: each project's roll-ups, once per change, in order.

A project's roll-ups are one run of ``<project>_rollups_job`` (``poc_table``, then ``registration_table``,
then ``progress_report``: Dagster runs them in dependency order within the run, so the report never sees an
old POC table). The sensor reads the instance's run records; per project:

* an *upstream run* materialized, or tried to, any of the project's input or date assets (a run of its
  inputs or dates job, or any run whose asset selection holds one of those assets, the UI's included);
* a *roll-up run* includes ``poc_table`` (the roll-ups job, the command line's, a backfill's);
* when an upstream run has **ended** (succeeded, failed or was cancelled) after the newest roll-up run was
  created, and none of the project's upstream or roll-up runs is queued or running, and no backfill is in
  progress, the roll-ups are requested, once (run key: that upstream run's id). A failed date is therefore
  listed in ``poc_table``'s ``dates_missing`` one tick after its run failed, and four dates requested at once
  give one roll-up run when the last of them ends.

The decision (``classify``, ``due``) is pure; the sensor only gathers run records. The cursor is small: the
time up to which run records were read, and per project the creation time of its newest roll-up run, the end
time and id of its newest ended upstream run.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Iterable

import dagster as dg
from dagster._core.execution.backfill import BulkActionStatus

from .assets import ProjectAssets
from .jobs import DATES, INPUTS, INPUTS_AND_DATE, ROLLUPS
from .sensors import TAG_PROJECT, TAG_TRIGGER

SENSOR_NAME = "progress_pipeline_rollups"
UPSTREAM, ROLLUP = "upstream", "rollup"
ACTIVE = [
    dg.DagsterRunStatus.QUEUED,
    dg.DagsterRunStatus.NOT_STARTED,
    dg.DagsterRunStatus.STARTING,
    dg.DagsterRunStatus.STARTED,
    dg.DagsterRunStatus.CANCELING,
]
ENDED = {dg.DagsterRunStatus.SUCCESS, dg.DagsterRunStatus.FAILURE, dg.DagsterRunStatus.CANCELED}
OVERLAP_SECONDS = 5.0  # run records are read again this far back: updates are idempotent (max), none is missed
RECORDS_PER_TICK = 1000


@dataclasses.dataclass
class ProjectRuns:
    """What the sensor remembers of one project."""

    rolled: float = 0.0  # creation time of the newest roll-up run (or of the sensor's request)
    ended: float = 0.0  # end time of the newest ended upstream run
    last: str = ""  # that run's id: the run key of the roll-ups it asks for


@dataclasses.dataclass(frozen=True)
class ProjectKeys:
    """How the sensor recognises a project's runs."""

    project: str
    upstream_jobs: frozenset[str]  # the inputs, dates and inputs-and-date jobs
    rollups_job: str
    upstream: frozenset
    poc_table: dg.AssetKey

    @classmethod
    def of(cls, pa: ProjectAssets, jobs: dict[str, str]) -> ProjectKeys:
        return cls(
            pa.project,
            frozenset(jobs[r] for r in (INPUTS, DATES, INPUTS_AND_DATE) if r in jobs),
            jobs[ROLLUPS],
            frozenset(pa.design_keys + pa.date_keys),
            pa.key("poc_table"),
        )


def classify(keys: ProjectKeys, job_name: str, asset_selection) -> str | None:
    """``ROLLUP``, ``UPSTREAM`` or None (not this project's) for a run of ``job_name`` selecting
    ``asset_selection`` (None: the whole job)."""
    if job_name == keys.rollups_job:
        return ROLLUP
    if job_name in keys.upstream_jobs:
        return ROLLUP if asset_selection and keys.poc_table in asset_selection else UPSTREAM
    if asset_selection:
        if keys.poc_table in asset_selection:
            return ROLLUP  # its own roll-ups run after its upstream steps
        if keys.upstream & set(asset_selection):
            return UPSTREAM
    return None


def due(state: dict[str, ProjectRuns], busy: set[str], backfill_running: bool) -> list[str]:
    """The projects whose roll-ups are to be requested now."""
    if backfill_running:
        return []
    return sorted(p for p, s in state.items() if s.ended > s.rolled and p not in busy)


def _dump(since: float, state: dict[str, ProjectRuns]) -> str:
    return json.dumps(
        {"v": 1, "since": round(since, 3), "p": {p: [s.rolled, s.ended, s.last] for p, s in sorted(state.items())}},
        separators=(",", ":"),
    )


def _load(cursor: str | None) -> tuple[float | None, dict[str, ProjectRuns]]:
    data = json.loads(cursor) if cursor else {}
    if data.get("v") != 1:
        return None, {}
    return data["since"], {p: ProjectRuns(*v) for p, v in data["p"].items()}


def _observe(records: Iterable, projects: list[ProjectKeys], state: dict[str, ProjectRuns]) -> None:
    """Fold ended and roll-up runs into ``state`` (idempotent: a record seen twice changes nothing)."""
    for record in records:
        run = record.dagster_run
        for keys in projects:
            kind = classify(keys, run.job_name, run.asset_selection)
            s = state.setdefault(keys.project, ProjectRuns())
            if kind == ROLLUP:
                s.rolled = max(s.rolled, record.create_timestamp.timestamp())
            elif kind == UPSTREAM and run.status in ENDED:
                end = record.end_time or record.update_timestamp.timestamp()
                if end > s.ended:
                    s.ended, s.last = end, run.run_id


def rollup_sensor(
    projects: list[ProjectAssets],
    jobs: dict[str, dict[str, str]],
    rollup_jobs: list,
    minimum_interval_seconds: int = 30,
) -> dg.SensorDefinition:
    """``jobs``: project -> its job names by role (``definitions.job_names``); ``rollup_jobs``: the roll-up job
    definitions the sensor may request."""
    keys = [ProjectKeys.of(pa, jobs[pa.project]) for pa in projects]

    @dg.sensor(
        name=SENSOR_NAME,
        jobs=rollup_jobs,
        minimum_interval_seconds=minimum_interval_seconds,
        default_status=dg.DefaultSensorStatus.RUNNING,
        description="Runs a project's roll-ups (POC table, registration table, report: one run, in that order) once "
        "after its date or input runs settle, whether they succeeded or failed: a failed date shows in "
        "dates_missing at once.",
    )
    def rollups(context: dg.SensorEvaluationContext):
        since, state = _load(context.cursor)
        now = time.time()
        after = None if since is None else dg.RunsFilter(updated_after=_utc(since - OVERLAP_SECONDS))
        records = context.instance.get_run_records(
            filters=after, limit=RECORDS_PER_TICK, order_by="update_timestamp", ascending=since is not None
        )
        _observe(records, keys, state)
        newest = max((r.update_timestamp.timestamp() for r in records), default=since or now)
        busy = set()
        for record in context.instance.get_run_records(filters=dg.RunsFilter(statuses=ACTIVE)):
            for k in keys:
                if classify(k, record.dagster_run.job_name, record.dagster_run.asset_selection):
                    busy.add(k.project)
        backfills = context.instance.get_backfills(status=BulkActionStatus.REQUESTED, limit=1)
        requests = []
        for project in due(state, busy, bool(backfills)):
            s = state[project]
            requests.append(
                dg.RunRequest(
                    run_key=f"rollups:{s.last}",
                    job_name=jobs[project][ROLLUPS],
                    tags={TAG_PROJECT: project, TAG_TRIGGER: "rollup-sensor", "progress_pipeline/after_run": s.last},
                )
            )
            s.rolled = now
        cursor = _dump(newest, state)
        if requests:
            context.log.info(f"roll-ups of {', '.join(r.tags[TAG_PROJECT] for r in requests)}")
            return dg.SensorResult(run_requests=requests, cursor=cursor)
        waiting = sorted(p for p, s in state.items() if s.ended > s.rolled)
        reason = f"waiting for runs of {', '.join(waiting)} to end" if waiting else "roll-ups up to date"
        return dg.SensorResult(cursor=cursor, skip_reason=reason)

    return rollups


def _utc(ts: float):
    import datetime as dt

    return dt.datetime.fromtimestamp(ts, tz=dt.timezone.utc)
