"""The Dagster code location: ``defs`` is built at load time from the projects in the lake's landing area.

``workspace.yaml`` (repo root) points here; ``dagster dev -h 127.0.0.1`` from the repo root loads it. The
lake is ``$PROGRESS_PIPELINE_LAKE`` or ``./data_lake``. A project dropped into ``landing/`` later appears
after a reload of the code location (UI: Deployment -> Reload), with its own sensor.
"""

from __future__ import annotations

from pathlib import Path

import dagster as dg

from ..io.lake import Lake, default_lake_root
from .assets import ProjectAssets, project_assets
from .checks import lake_checks_schedule, project_checks
from .io_manager import LakeIOManager
from .resources import LakeResource, PipelineSettings
from .sensors import TAG_PROJECT, rollup_automation_sensor, scan_upload_sensor


def project_jobs(pa: ProjectAssets) -> list:
    """Two jobs per project, for the Jobs page and ``dagster job backfill``: the date chain (partitioned) and
    the project inputs (unpartitioned)."""
    return [
        dg.define_asset_job(
            f"{pa.prefix}_scan_dates_job",
            selection=dg.AssetSelection.assets(*pa.date_keys),  # partitioned by pa.partitions_def (inferred)
            tags={TAG_PROJECT: pa.project},
            description=f"Ingest, register, segment and measure one scan date of {pa.project} (a partition).",
        ),
        dg.define_asset_job(
            f"{pa.prefix}_project_inputs_job",
            selection=dg.AssetSelection.assets(*pa.design_keys),
            tags={TAG_PROJECT: pa.project},
            description=f"Read and validate {pa.project}'s project folder and build its virtual cloud.",
        ),
    ]


def build_definitions(lake_root: Path | str | None = None, *, sensor_interval_seconds: int = 30) -> dg.Definitions:
    root = default_lake_root(lake_root).absolute()
    projects = [project_assets(name) for name in Lake(root).landing_projects()]
    sensors = [scan_upload_sensor(pa, minimum_interval_seconds=sensor_interval_seconds) for pa in projects]
    if projects:
        sensors.append(rollup_automation_sensor(projects, minimum_interval_seconds=sensor_interval_seconds))
    return dg.Definitions(
        assets=[a for pa in projects for a in pa.assets],
        asset_checks=[c for pa in projects for c in project_checks(pa)],
        sensors=sensors,
        jobs=[job for pa in projects for job in project_jobs(pa)],
        schedules=[lake_checks_schedule(pa) for pa in projects],
        resources={
            "io_manager": LakeIOManager(root=str(root)),
            "lake": LakeResource(root=str(root)),
            "pipeline_settings": PipelineSettings(),
        },
        # A date's steps share one process: each step of its own reloads the date's clouds (measured 3x slower).
        executor=dg.in_process_executor,
    )


@dg.definitions
def defs() -> dg.Definitions:
    return build_definitions()
