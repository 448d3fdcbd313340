"""Materializing a project's assets in-process: what ``progress-pipeline run`` and ``backfill`` do.

The same definitions as the UI's, run one Dagster run per job: ``<project>_project_inputs_job``, then one
``<project>_scan_dates_job`` run per scan date (a failed date does not stop the others and stays visible as
that partition's failure), then ``<project>_rollups_job`` over the dates that succeeded. The runs are recorded
in the persistent instance of ``instance.open_instance`` ($DAGSTER_HOME, production: deploy/dagster.yaml
on PostgreSQL; else ``<lake>/.dagster``) under those
job names, with the lake and the method override in their run config, so the UI shows them and re-executes
them as they were.

``run`` holds its project's lock in the lake for the whole run (a second one is refused with one line),
removes the temp files of killed writers first, and writes no roll-up when a date failed: the lake keeps
the roll-ups of the last complete run, and the error names the user's file, not its landing copy. The
``matches_lineage`` checks (``lineage_checks.py``) are left out of the command line's runs (they would hash
what the run just wrote); the UI's runs, the hourly schedule and ``verify`` run them.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path

import dagster as dg
import numpy as np

from ..errors import InputError, PipelineError, one_line
from ..io.lake import Lake, contract_files
from ..io.locks import holding
from ..io.project import load_project
from ..stages import ProjectResult
from . import codec
from .assets import REPORT_ASSETS, ProjectAssets, project_assets
from .instance import execute_job, open_instance
from .io_manager import LakeIOManager
from .lineage_checks import CHECK as LINEAGE_CHECK
from .resources import LakeResource, PipelineSettings
from .reuse import current_dates, inputs_current, rollups_current
from .sensors import TAG_PROJECT, TAG_TRIGGER

QUIET = {"loggers": {"console": {"config": {"log_level": "CRITICAL"}}}}  # the CLI prints tables, not logs


class RunFailed(PipelineError):
    """A step of the in-process materialization failed; the message is that step's one-line reason."""


@dataclasses.dataclass(frozen=True)
class DateOutcome:
    date: str
    ok: bool
    error: str | None
    run_id: str


@dataclasses.dataclass(frozen=True)
class LakeRun:
    project: str
    outcomes: list[DateOutcome]
    rollup_error: str | None

    @property
    def failed(self) -> list[DateOutcome]:
        return [o for o in self.outcomes if not o.ok]


def failure_message(result) -> str:
    """The first failed step's reason, on one line."""
    return first_failure(result.all_events)


def first_failure(events) -> str:
    """The first failed step's reason among Dagster ``events``, on one line (the user's one-line error where
    the step raised one, else the innermost error that is not Dagster's own)."""
    for event in events:
        if event.is_step_failure:
            data = event.step_failure_data
            if data.user_failure_data and data.user_failure_data.description:
                text = data.user_failure_data.description
            else:
                err = data.error
                while err.cause is not None and err.cls_name.startswith("Dagster"):
                    err = err.cause
                text = f"{event.step_key}: {err.message}"
            return " ".join(text.split())
    return "the run failed before any step ran"


GONE_FROM_LANDING = "its scans are no longer in landing (deleted)"


def register_project_folder(project_dir: Path, lake: Lake, method: str | None = None, project=None) -> str:
    """Validate a project folder (input errors surface here, before anything lands; ``project``: it loaded
    already), then copy it into the lake's landing area. Returns the project name."""
    project = project or load_project(Path(project_dir))
    PipelineSettings(method=method or "").apply(project.config)  # an unknown --method fails here, before landing
    with holding(lake.lock(project.config.name)):
        lake.register_project(Path(project_dir), project.config.name, on_revised=_say_revised)
    return project.config.name


def _say_revised(rel: str, why: str, kept_at: str) -> None:
    print(
        f"progress-pipeline: {one_line(rel)} {one_line(why)}; the lake keeps the earlier one at {one_line(kept_at)}"
        " and computes again what derives from it",
        file=sys.stderr,
    )


def run_config(lake: Lake, method: str | None = None, coarse: str | None = None) -> dict:
    """A CLI run's config: the lake and the method / coarse override as resource config (the UI shows them in
    the run's config and a re-execution keeps them), console logs off."""
    root = str(lake.location)  # the folder made absolute, or the s3:// URL
    settings = {"method": method or "", "coarse": coarse or ""}
    return {
        "resources": {
            "io_manager": {"config": {"root": root}},
            "lake": {"config": {"root": root}},
            "pipeline_settings": {"config": settings},
        },
        **QUIET,
    }


def _job_defs(lake: Lake, project: str) -> dict[str, dg.JobDefinition]:
    """The project's jobs as the code location on ``lake`` defines them: inputs, dates, roll-ups."""
    from .definitions import build_definitions, job_names

    defs = build_definitions(lake.location)
    return {kind: defs.resolve_job_def(name) for kind, name in job_names(project).items()}


def user_paths(message: str, lake: Lake, project: str, project_dir: Path | None) -> str:
    """An error about a landing copy, about the user's file instead (where the project folder has it); a scan
    only in the landing area says how to take it out."""
    landing = lake.landing_dir(project)
    in_folder = set(contract_files(Path(project_dir))) if project_dir else set()
    for rel in contract_files(landing):
        copy = one_line(str(landing / rel))
        if copy not in message:
            continue
        if rel in in_folder:
            message = message.replace(copy, one_line(str(Path(project_dir) / rel)))
        elif rel.startswith("scans/"):
            message += (
                f" (a scan in the lake's landing area, not in the project folder: take it out with"
                f" progress-pipeline withdraw {project} {one_line(Path(rel).name)} --lake {lake.location})"
            )
    return message


def run_resources(lake: Lake, method: str | None = None, coarse: str | None = None) -> dict:
    """The resources of an in-process run on ``lake`` (the same as the code location's)."""
    root = lake.location
    return {
        "io_manager": LakeIOManager(root=root),
        "lake": LakeResource(root=root),
        "pipeline_settings": PipelineSettings(method=method or "", coarse=coarse or ""),
    }


def materialize_project(
    lake: Lake,
    project: str,
    instance: dg.DagsterInstance,
    *,
    method: str | None = None,
    dates: list[str] | None = None,
    on_date=None,
    tags: dict[str, str] | None = None,
    coarse: str | None = None,
    rollups_after_failure: bool = True,
    report: bool = True,
    reuse: bool = False,
) -> LakeRun:
    """The project inputs, then one run per scan date (all of landing's, or ``dates``), then the roll-ups;
    ``report=False`` leaves out the report's assets (the labelled clouds and pages). ``reuse``: the project
    inputs and the dates whose files in the lake are what a new materialization would give (``reuse.py``) are
    kept, not computed again, and so are the roll-ups when every file they read is (``reuse.rollups_current``).
    With ``rollups_after_failure`` False no roll-up is written when a date failed (the lake keeps the last
    ones)."""
    pa = project_assets(project)
    skip = set() if report else {pa.key(n) for n in REPORT_ASSETS}
    date_assets = [k for k in pa.date_keys if k not in skip]
    landing_dates = [e.key for e in lake.scan_listing(project).epochs]
    if dates:
        unknown = [d for d in dates if d not in landing_dates]
        if unknown:
            raise InputError(lake.scans_dir(project), f"no scan files for {', '.join(unknown)}")
    else:
        dates = landing_dates
    known = set(instance.get_dynamic_partitions(pa.partitions_def.name))
    new = [d for d in landing_dates if d not in known]
    if new:
        instance.add_dynamic_partitions(pa.partitions_def.name, new)
    jobs = _job_defs(lake, project)
    config = run_config(lake, method, coarse)
    run_tags = {TAG_TRIGGER: "cli", **(tags or {})}

    def run(kind: str, partition=None):
        keys = _selection(pa, kind, skip)
        return execute_job(
            instance,
            jobs[kind],
            partition=partition,
            asset_selection=keys,
            run_config=config,
            tags=run_tags,
            leave_out_checks={LINEAGE_CHECK},
        )

    if not (reuse and inputs_current(lake, project, method, coarse)):
        inputs = run("inputs")
        if not inputs.success:
            raise RunFailed(None, failure_message(inputs))
    kept = current_dates(lake, project, dates, [k.path[-1] for k in date_assets]) if reuse else set()
    outcomes = []
    for date in dates:
        if on_date:
            on_date(date)
        if date in kept:
            outcomes.append(DateOutcome(date, True, None, "kept"))
            continue
        r = run("dates", date)
        outcomes.append(DateOutcome(date, r.success, None if r.success else failure_message(r), r.run_id))
    if not rollups_after_failure and any(not o.ok for o in outcomes):
        return LakeRun(project, outcomes, None)
    lake.retire_dates_not_in(project, landing_dates, GONE_FROM_LANDING)
    dated = {key for d in pa.assets for key, deps in d.asset_deps.items() if deps & set(pa.date_keys)}
    rollup_assets = {k.path[-1]: k in dated for k in pa.rollup_keys if k not in skip}
    if reuse and all(o.ok for o in outcomes) and rollups_current(lake, project, landing_dates, rollup_assets):
        return LakeRun(project, outcomes, None)  # nothing they read has changed: kept, as the dates are
    rollups = run("rollups")
    return LakeRun(project, outcomes, None if rollups.success else failure_message(rollups))


def submit_backfill(
    lake: Lake,
    project: str,
    instance: dg.DagsterInstance,
    *,
    dates: list[str] | None = None,
    method: str | None = None,
) -> tuple[str, int]:
    """A Dagster asset backfill of the project (its inputs, the dates, the roll-ups), submitted for the daemon
    to run: it shows in the UI's Backfills tab. Returns its id and the number of dates."""
    import time

    from dagster._core.definitions.assets.graph.asset_graph_subset import AssetGraphSubset
    from dagster._core.definitions.partitions.context import partition_loading_context
    from dagster._core.execution.backfill import PartitionBackfill
    from dagster._core.utils import make_new_backfill_id

    pa = project_assets(project)
    landing_dates = [e.key for e in lake.scan_listing(project).epochs]
    unknown = [d for d in dates or [] if d not in landing_dates]
    if unknown:
        raise InputError(lake.scans_dir(project), f"no scan files for {', '.join(unknown)}")
    dates = dates or landing_dates
    known = set(instance.get_dynamic_partitions(pa.partitions_def.name))
    if new := [d for d in landing_dates if d not in known]:
        instance.add_dynamic_partitions(pa.partitions_def.name, new)
    with partition_loading_context(dynamic_partitions_store=instance):
        subset = AssetGraphSubset(
            partitions_subsets_by_asset_key={
                k: pa.partitions_def.subset_with_partition_keys(dates) for k in pa.date_keys
            },
            non_partitioned_asset_keys={*pa.design_keys, *pa.rollup_keys},
        )
    config = run_config(lake, method)
    del config["loggers"]  # the daemon's runs log to the UI as usual
    backfill = PartitionBackfill.from_asset_graph_subset(
        backfill_id=make_new_backfill_id(),
        backfill_timestamp=time.time(),
        tags={TAG_PROJECT: project, TAG_TRIGGER: "cli-backfill"},
        dynamic_partitions_store=instance,
        asset_graph_subset=subset,
        title=f"{project}: {len(dates)} scan dates",
        description="submitted by progress-pipeline backfill --daemon",
        run_config=config,
    )
    instance.add_backfill(backfill)
    return backfill.backfill_id, len(dates)


def _selection(pa: ProjectAssets, kind: str, skip: set) -> list[dg.AssetKey] | None:
    """The job's assets less ``skip`` (None: the whole job)."""
    keys = {"inputs": pa.design_keys, "dates": pa.date_keys, "rollups": pa.rollup_keys}[kind]
    kept = [k for k in keys if k not in skip]
    return None if len(kept) == len(keys) else kept


def refresh_rollups(lake: Lake, project: str) -> str | None:
    """Re-materialize a project's roll-ups over its landing dates (after ``withdraw``): a run of its roll-ups
    job in the persistent instance; the failure, if any. Nothing to do before the project's inputs are in
    the lake."""
    if not lake.has_asset(lake.asset_rel(project, "registration_settings")):
        return None
    pa = project_assets(project)
    with open_instance(lake.root) as instance:
        dates = [e.key for e in lake.scan_listing(project).epochs]
        lake.retire_dates_not_in(project, dates, GONE_FROM_LANDING)
        known = set(instance.get_dynamic_partitions(pa.partitions_def.name))
        if new := [d for d in dates if d not in known]:
            instance.add_dynamic_partitions(pa.partitions_def.name, new)
        for gone in sorted(known - set(dates)):  # withdrawn: the date leaves the partitions and the roll-ups
            instance.delete_dynamic_partition(pa.partitions_def.name, gone)
        result = execute_job(
            instance,
            _job_defs(lake, project)["rollups"],
            run_config=run_config(lake),
            tags={TAG_TRIGGER: "cli-withdraw"},
            leave_out_checks={LINEAGE_CHECK},
        )
    return None if result.success else failure_message(result)


def _read(lake: Lake, project: str, asset: str, partition: str | None = None):
    stored = lake.read_asset(lake.asset_rel(project, asset, partition))
    return codec.CODECS[asset][1](stored.table, stored.data)


class LakeScans(Mapping):
    """date -> the date's stored as-built points (scan frame, cropped), read from the lake on access, one date
    at a time: what the report needs, without reading and cropping the scan files again."""

    def __init__(self, lake: Lake, project: str, dates):
        self._lake, self._project, self._dates = lake, project, list(dates)

    def __getitem__(self, date: str) -> np.ndarray:
        return _read(self._lake, self._project, "as_built_cloud", date).points

    def __contains__(self, date) -> bool:  # without reading the cloud (Mapping's default reads it)
        return date in self._dates

    def __iter__(self) -> Iterator[str]:
        return iter(self._dates)

    def __len__(self) -> int:
        return len(self._dates)


def read_virtual_cloud(lake: Lake, project: str):
    return _read(lake, project, "virtual_cloud").cloud


def read_transforms(lake: Lake, project: str, dates) -> dict[str, np.ndarray]:
    """date -> the date's exact composite design -> scan transform."""
    return {d: _read(lake, project, "registration", d).registration.transform for d in dates}


def read_result(lake: Lake, project: str) -> ProjectResult:
    """The CLI's tables, from the lake's roll-ups."""
    return ProjectResult(
        poc=_read(lake, project, "poc_table").table, registration=_read(lake, project, "registration_table").table
    )


def run_in_lake(
    project_dir: Path,
    lake_root: Path | str,
    method: str | None = None,
    on_date=None,
    coarse: str | None = None,
    report: bool = True,
    reuse: bool = True,
    project=None,
    keep_going: bool = False,
) -> ProjectResult:
    """``progress-pipeline run``: register the folder in the lake, materialize every date in-process into
    the persistent instance (``instance.open_instance``), return the tables built from the lake. Any failed
    date raises its reason; with ``keep_going`` (``evaluate``'s scoring) the roll-ups are built from the dates
    that were measured and the others are listed in the result's ``refused``. ``method`` and ``coarse``
    override project.toml's for this run; ``reuse``: what the lake already holds for unchanged inputs and code
    is kept (``reuse.py``)."""
    lake = Lake(lake_root)
    project = project or load_project(Path(project_dir))  # input errors surface here, before anything lands
    name = project.config.name
    with holding(lake.lock(name)):  # a second run of this project on this lake is refused with one line
        lake.reap_stale_temps()  # left by a writer killed mid-write
        register_project_folder(project_dir, lake, method, project)
        lake.record_unread(name)  # files of scans/ that are no scans: their bytes in the lineage (verify checks them)
        with open_instance(lake.root) as instance:
            out = materialize_project(
                lake,
                name,
                instance,
                method=method,
                on_date=on_date,
                coarse=coarse,
                rollups_after_failure=keep_going,
                report=report,
                reuse=reuse,
            )
        if out.failed and (not keep_going or len(out.failed) == len(out.outcomes)):
            raise RunFailed(None, user_paths(out.failed[0].error, lake, name, project_dir))
        if out.rollup_error:
            raise RunFailed(None, user_paths(out.rollup_error, lake, name, project_dir))
        refused = {o.date: user_paths(o.error, lake, name, project_dir) for o in out.failed}
        return dataclasses.replace(read_result(lake, name), refused=refused)
