"""The Dagster code location: ``defs`` is built at load time from the projects in the lake's landing area.

``workspace.yaml`` (repo root) points here; ``dagster dev -h 127.0.0.1`` from the repo root loads it. The
lake is ``$PROGRESS_PIPELINE_LAKE`` or ``./data_lake``. A project dropped into ``landing/`` later appears
after a reload of the code location (UI: Deployment -> Reload), with its own sensor. The sensors tick every
``$PROGRESS_PIPELINE_SENSOR_INTERVAL`` seconds (default 30).
"""

from __future__ import annotations

import os
from pathlib import Path

import dagster as dg

from ..io.lake import Lake, default_lake_root
from .alerts import alert_sensor
from .assets import DEFAULT_OWNERS, project_assets
from .checks import cadence_checks, monitoring_of, quality_checks
from .io_manager import LakeIOManager
from .jobs import ROLLUPS, job_names, project_jobs
from .lineage_checks import lake_checks_schedule, project_checks
from .resources import LakeResource, PipelineSettings
from .rollups import rollup_sensor
from .sensors import scan_upload_sensor

CADENCE_JOB = "progress_pipeline_scan_cadence_job"


def build_definitions(
    lake_root: Path | str | None = None, *, sensor_interval_seconds: int = 30, executor=dg.in_process_executor
) -> dg.Definitions:
    """The code location over the lake's landing projects. ``executor``: how a run's steps execute; in one
    process by default (a date's steps each in a process of their own reload its clouds: measured 3x slower,
    docs/performance.md); ``sensor_interval_seconds``: the sensors' minimum interval (tests shorten it)."""
    lake = Lake(default_lake_root(lake_root))
    root = lake.location  # the folder made absolute, or the s3:// URL
    names = lake.landing_projects()
    projects = [project_assets(name, monitoring_of(lake, name).owners or DEFAULT_OWNERS) for name in names]
    jobs = {pa.project: project_jobs(pa) for pa in projects}
    sensors = [
        scan_upload_sensor(pa, jobs[pa.project], minimum_interval_seconds=sensor_interval_seconds) for pa in projects
    ]
    schedules = []
    if projects:
        rollup_jobs = [js[ROLLUPS] for js in jobs.values()]
        names_by_project = {pa.project: job_names(pa.project) for pa in projects}
        sensors.append(rollup_sensor(projects, names_by_project, rollup_jobs, sensor_interval_seconds))
        sensors.append(alert_sensor(projects, minimum_interval_seconds=sensor_interval_seconds))
        cadence_job = dg.define_asset_job(
            CADENCE_JOB,
            selection=dg.AssetSelection.checks(*cadence_checks(projects)),
            description="Every project's scan_cadence check (is a scan overdue?), without materializing anything.",
        )
        schedules.append(
            dg.ScheduleDefinition(
                name="progress_pipeline_scan_cadence",
                job=cadence_job,
                cron_schedule="0 6 * * *",
                default_status=dg.DefaultScheduleStatus.RUNNING,
                description="Checks every morning (06:00) whether a project's next scan is overdue.",
            )
        )
    return dg.Definitions(
        assets=[a for pa in projects for a in pa.assets],
        asset_checks=[c for pa in projects for c in quality_checks(pa) + project_checks(pa)],
        sensors=sensors,
        schedules=schedules + [lake_checks_schedule(pa) for pa in projects],
        jobs=[job for js in jobs.values() for job in js.values()],
        resources={
            "io_manager": LakeIOManager(root=str(root)),
            "lake": LakeResource(root=str(root)),
            "pipeline_settings": PipelineSettings(),
        },
        executor=executor,
    )


SENSOR_INTERVAL_ENV = "PROGRESS_PIPELINE_SENSOR_INTERVAL"


@dg.definitions
def defs() -> dg.Definitions:
    return build_definitions(sensor_interval_seconds=int(os.environ.get(SENSOR_INTERVAL_ENV) or 30))
