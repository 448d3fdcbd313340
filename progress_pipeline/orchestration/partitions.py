"""Names on the Dagster side: asset key prefixes, group names and the per-project scan-date partitions.

Project names are [a-z0-9-]+; Dagster names (asset key parts, group names, partitions-definition names,
job and sensor names) allow [A-Za-z0-9_] only, so hyphens become underscores (no clash is possible:
project names hold no underscores). Dynamic partitions definitions are global to a Dagster instance,
hence one uniquely named definition per project: ``<prefix>_scan_dates``. Partition keys are ISO dates.

Every date asset of every project is in one concurrency pool, ``DATE_POOL``: with the production instance's
run-level pools (deploy/dagster.yaml) a date run holds one slot of it while it runs, so the pool's limit is
how many dates compute at once on the workers (``orchestration/backfills.py`` sets it).
"""

from __future__ import annotations

import dagster as dg

DATE_POOL = "progress_pipeline_scan_dates"


def dagster_name(project: str) -> str:
    """``truax-creek`` -> ``truax_creek`` (key prefix and group name of the project's assets)."""
    return project.replace("-", "_")


def partitions_def_name(project: str) -> str:
    return f"{dagster_name(project)}_scan_dates"


def scan_dates(project: str) -> dg.DynamicPartitionsDefinition:
    return dg.DynamicPartitionsDefinition(name=partitions_def_name(project))
