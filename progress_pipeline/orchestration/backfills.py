"""Dates in parallel: a project's scan dates handed to the Dagster daemon as one asset backfill, at most K of
them computing at once.

* ``submit_backfill`` registers the dates as partitions and adds a Dagster asset backfill of the project
  inputs, the chosen dates (one run per date) and the roll-ups. The daemon runs it: the inputs first, then the
  dates, then the roll-ups once every date has ended. Its state is in the instance (PostgreSQL in production),
  so a daemon that is killed and started again carries on where it was: a date already requested is not
  requested again.
* K is the limit of the dates' concurrency pool (``partitions.DATE_POOL``; every date asset is in it). With
  the production instance's run-level pools (deploy/dagster.yaml) a date run holds one slot while it runs,
  so the run queue launches at most K date runs at once, whatever launched them (backfill, sensor, UI).
* ``default_parallel_dates`` chooses K from the memory a date run needs (measured, docs/performance.md), the
  memory available and the cores.
"""

from __future__ import annotations

import dataclasses
import time
import uuid
from collections.abc import Callable

import dagster as dg
from dagster._core.definitions.partitions.context import partition_loading_context
from dagster._core.definitions.selector import PartitionRangeSelector, PartitionsByAssetSelector, PartitionsSelector
from dagster._core.execution.backfill import BULK_ACTION_TERMINAL_STATUSES, BulkActionStatus, PartitionBackfill

from .assets import REPORT_ASSETS, ProjectAssets
from .partitions import DATE_POOL

TAG_BACKFILL = "dagster/backfill"  # Dagster's own tag on every run of a backfill

# Peak resident memory of one date run (its own process: the project's virtual cloud, the date's scan, the
# registration and coverage structures): a fixed part (Python, Dagster, numpy/open3d, the virtual cloud) plus
# a part per scan point of the date. Fitted, with a little headroom, on two measurements of 2026-12-15
# (docs/performance.md): 1.03 GB for a 0.5 M-point date run (benchmarks/parallel_dates.py) and 1.50-1.56 GB
# at 6 M points (the daemon's run worker; `run --export`).
DATE_RUN_BASE_BYTES = 1 << 30
DATE_RUN_BYTES_PER_POINT = 100
MEMORY_HEADROOM = 0.8  # of the available memory: the code server, the daemon and the page cache keep the rest


def date_run_bytes(points_per_date: int) -> int:
    """Peak resident memory of a date run of ``points_per_date`` scan points (all passes of the date)."""
    return DATE_RUN_BASE_BYTES + DATE_RUN_BYTES_PER_POINT * int(points_per_date)


def default_parallel_dates(points_per_date: int, available_bytes: int, cores: int) -> int:
    """K: as many dates at once as fit in the available memory, at most one per core, at least one."""
    by_memory = int(MEMORY_HEADROOM * available_bytes // date_run_bytes(points_per_date))
    return max(1, min(cores, by_memory))


def parallel_dates(instance: dg.DagsterInstance) -> int | None:
    """The dates' pool limit set in the instance (None: not set, the instance's default_limit applies)."""
    if DATE_POOL not in instance.event_log_storage.get_concurrency_keys():
        return None
    return instance.event_log_storage.get_concurrency_info(DATE_POOL).slot_count


def set_parallel_dates(instance: dg.DagsterInstance, k: int) -> None:
    """At most ``k`` date runs at once on this instance (the limit of the dates' pool)."""
    if k < 1:
        raise ValueError(f"dates in parallel must be at least 1, not {k}")
    instance.event_log_storage.set_concurrency_slots(DATE_POOL, k)


def submit_backfill(
    instance: dg.DagsterInstance,
    asset_graph,
    pa: ProjectAssets,
    dates: list[str],
    *,
    tags: dict[str, str] | None = None,
    include_inputs: bool = True,
    include_rollups: bool = True,
    report: bool = True,
) -> str:
    """Add an asset backfill of ``dates`` of the project (and its inputs and roll-ups) for the daemon; its id.
    ``asset_graph``: the code location's (``build_definitions(...).resolve_asset_graph()``); ``report=False``
    leaves out the report's assets (as ``run --no-report``)."""
    skip = set() if report else {pa.key(n) for n in REPORT_ASSETS}
    known = set(instance.get_dynamic_partitions(pa.partitions_def.name))
    new = [d for d in dates if d not in known]
    if new:
        instance.add_dynamic_partitions(pa.partitions_def.name, new)
    ranges = PartitionsSelector(ranges=[PartitionRangeSelector(start=d, end=d) for d in sorted(dates)])
    selectors = [PartitionsByAssetSelector(asset_key=key, partitions=ranges) for key in pa.date_keys if key not in skip]
    if include_inputs:
        selectors += [PartitionsByAssetSelector(asset_key=key) for key in pa.design_keys]
    if include_rollups:
        selectors += [PartitionsByAssetSelector(asset_key=key) for key in pa.rollup_keys if key not in skip]
    backfill_id = uuid.uuid4().hex[:8]
    with partition_loading_context(dynamic_partitions_store=instance):  # the dates are the instance's partitions
        backfill = PartitionBackfill.from_partitions_by_assets(
            backfill_id=backfill_id,
            asset_graph=asset_graph,
            backfill_timestamp=time.time(),
            tags=dict(tags or {}),
            dynamic_partitions_store=instance,
            partitions_by_assets=selectors,
            title=f"{pa.project}: {len(dates)} scan dates",
            description=f"progress-pipeline backfill of {pa.project}: {', '.join(sorted(dates))}",
            run_config=None,
        )
    instance.add_backfill(backfill)
    return backfill_id


@dataclasses.dataclass(frozen=True)
class BackfillOutcome:
    backfill_id: str
    status: str  # Dagster's BulkActionStatus name
    dates: dict[str, str]  # date -> status of its newest run (SUCCESS, FAILURE, ..., or NOT_RUN)
    runs_per_date: dict[str, int]  # date -> how many runs the backfill launched for it
    rollups: str  # status of the newest unpartitioned run after the dates (roll-ups), or NOT_RUN

    @property
    def failed(self) -> list[str]:
        return [d for d, s in self.dates.items() if s != "SUCCESS"]


def backfill_outcome(instance: dg.DagsterInstance, backfill_id: str, dates: list[str]) -> BackfillOutcome:
    backfill = instance.get_backfill(backfill_id)
    if backfill is None:
        raise KeyError(f"no backfill {backfill_id} in this Dagster instance")
    runs = instance.get_runs(filters=dg.RunsFilter(tags={TAG_BACKFILL: backfill_id}))  # newest first
    newest: dict[str, str] = {}
    count: dict[str, int] = {}
    rollups = "NOT_RUN"
    for run in runs:
        date = run.tags.get("dagster/partition")
        if date is None:
            if (
                rollups == "NOT_RUN"
                and run.asset_selection
                and any(k.path[-1] == "poc_table" for k in run.asset_selection)
            ):
                rollups = run.status.value
            continue
        count[date] = count.get(date, 0) + 1
        newest.setdefault(date, run.status.value)
    return BackfillOutcome(
        backfill_id,
        backfill.status.value,
        {d: newest.get(d, "NOT_RUN") for d in sorted(dates)},
        {d: count.get(d, 0) for d in sorted(dates)},
        rollups,
    )


def wait_for_backfill(
    instance: dg.DagsterInstance,
    backfill_id: str,
    dates: list[str],
    *,
    poll_seconds: float = 2.0,
    timeout_seconds: float | None = None,
    on_progress: Callable[[BackfillOutcome], None] | None = None,
) -> BackfillOutcome:
    """Poll until the backfill has ended (the daemon must be running); its outcome."""
    deadline = None if timeout_seconds is None else time.monotonic() + timeout_seconds
    while True:
        outcome = backfill_outcome(instance, backfill_id, dates)
        if on_progress:
            on_progress(outcome)
        if BulkActionStatus(outcome.status) in BULK_ACTION_TERMINAL_STATUSES:
            return outcome
        if deadline is not None and time.monotonic() > deadline:
            raise TimeoutError(f"backfill {backfill_id} still {outcome.status} after {timeout_seconds:.0f} s")
        time.sleep(poll_seconds)
