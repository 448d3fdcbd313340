"""A project's named jobs: every run, the command line's and the sensors', is a run of one of them, so the UI
files it under the project's job, "View job" opens it and Re-execute launches it again.

Per project (prefix ``p``): ``p_project_inputs_job`` (unpartitioned), ``p_scan_dates_job`` (one scan date, a
partition), ``p_inputs_and_date_job`` (both in one run: the upload sensor's first run of a project whose inputs
this instance has not materialized yet) and ``p_rollups_job``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import dagster as dg

from .partitions import dagster_name

if TYPE_CHECKING:
    from .assets import ProjectAssets

TAG_PROJECT = "progress_pipeline/project"
INPUTS, DATES, INPUTS_AND_DATE, ROLLUPS = "inputs", "dates", "inputs_and_date", "rollups"
# A whole run of these writes the project inputs (io_manager: it holds the project's lock exclusively).
WRITES_INPUTS = ("_project_inputs_job", "_inputs_and_date_job")


def job_names(project: str) -> dict[str, str]:
    """The project's job names by role: ``inputs``, ``dates`` (partitioned by scan date), ``inputs_and_date``,
    ``rollups``."""
    prefix = dagster_name(project)
    return {
        INPUTS: f"{prefix}_project_inputs_job",
        DATES: f"{prefix}_scan_dates_job",
        INPUTS_AND_DATE: f"{prefix}_inputs_and_date_job",
        ROLLUPS: f"{prefix}_rollups_job",
    }


def project_jobs(pa: ProjectAssets) -> dict:
    """The project's jobs by role, for the Jobs page, the command line's runs, the sensors' requests and
    ``dagster job backfill``."""
    names, tags = job_names(pa.project), {TAG_PROJECT: pa.project}
    return {
        DATES: dg.define_asset_job(
            names[DATES],
            selection=dg.AssetSelection.assets(*pa.date_keys),  # partitioned by pa.partitions_def (inferred)
            tags=tags,
            description=f"Ingest, register, segment and measure one scan date of {pa.project} (a partition).",
        ),
        INPUTS: dg.define_asset_job(
            names[INPUTS],
            selection=dg.AssetSelection.assets(*pa.design_keys),
            tags=tags,
            description=f"Read and validate {pa.project}'s project folder and build its virtual cloud.",
        ),
        INPUTS_AND_DATE: dg.define_asset_job(
            names[INPUTS_AND_DATE],
            selection=dg.AssetSelection.assets(*pa.design_keys, *pa.date_keys),
            tags=tags,
            description=f"{pa.project}'s project inputs and one scan date (a partition) in one run: what the upload "
            "sensor runs for the first scan of a project whose inputs this instance has not materialized yet.",
        ),
        ROLLUPS: dg.define_asset_job(
            names[ROLLUPS],
            selection=dg.AssetSelection.assets(*pa.rollup_keys),
            tags=tags,
            description=f"{pa.project}'s POC table (the rules across dates), registration table and report, over "
            "every date in the lake (the roll-up sensor runs it once the dates settle).",
        ),
    }
