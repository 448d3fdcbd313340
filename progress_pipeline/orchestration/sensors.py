"""The upload sensor (one per project, running by default); the roll-ups are ``rollups.py``'s sensor.

The upload sensor watches ``<lake>/landing/<project>/scans/`` (a folder, or a bucket's prefix: size, ETag and
last-modified stable across ticks); what it decides is ``uploads.decide`` (the
rules are there, tested without Dagster). This wrapper only gathers what the decision needs: the listing,
the hashes it asks for, the partitions and the outcome of the runs it requested.
"""

import contextlib

import dagster as dg
from dagster import SensorEvaluationContext

from ..errors import LakeError
from ..io.lake import LANDING, sha256_file
from . import jobs as roles
from . import uploads
from .assets import ProjectAssets
from .jobs import TAG_PROJECT
from .resources import LakeResource

TAG_TRIGGER = "progress_pipeline/trigger"
_ENDED = {dg.DagsterRunStatus.SUCCESS: uploads.SUCCESS, dg.DagsterRunStatus.FAILURE: uploads.FAILURE}
_ENDED[dg.DagsterRunStatus.CANCELED] = uploads.FAILURE
# The roll-ups after a failed date are the roll-up sensor's (rollups.py: once every run of the project has ended,
# so a retry and the failure it follows give one roll-up run); those after removed dates stay this sensor's.
FAILED_ROLLUPS = "rollups:failed:"


def run_outcomes(instance: dg.DagsterInstance, run_keys, sensor_name: str) -> dict[str, str]:
    """run key -> how its (newest) run ended, for the runs this sensor requested."""
    out = {}
    for key in run_keys:
        tags = {"dagster/run_key": key, "dagster/sensor_name": sensor_name}
        runs = instance.get_runs(filters=dg.RunsFilter(tags=tags), limit=1)
        out[key] = _ENDED.get(runs[0].status, uploads.PENDING) if runs else uploads.PENDING
    return out


def scan_upload_sensor(
    pa: ProjectAssets,
    jobs: dict | None = None,
    *,
    minimum_interval_seconds: int = 30,
    limits: uploads.Limits | None = None,
    default_status: dg.DefaultSensorStatus = dg.DefaultSensorStatus.RUNNING,
) -> dg.SensorDefinition:
    """``jobs``: the project's jobs by role (``jobs.project_jobs``; the same objects as the definitions'): every
    run it requests is a run of one of them, with that job's whole selection."""
    name, limits = f"{pa.prefix}_scan_upload_sensor", limits or uploads.Limits()
    jobs = jobs or roles.project_jobs(pa)
    role = {uploads.DATE: roles.DATES, uploads.INPUTS: roles.INPUTS, uploads.ROLLUPS: roles.ROLLUPS}
    role[uploads.INPUTS_AND_DATE] = roles.INPUTS_AND_DATE
    selection = {uploads.DATE: pa.date_keys, uploads.INPUTS: pa.design_keys, uploads.ROLLUPS: pa.rollup_keys}
    selection[uploads.INPUTS_AND_DATE] = pa.design_keys + pa.date_keys

    @dg.sensor(
        name=name,
        jobs=list(jobs.values()),
        minimum_interval_seconds=minimum_interval_seconds,
        default_status=default_status,
        description=f"Watches landing/{pa.project}/scans/: a date whose files are complete (unchanged over two ticks) "
        "and new or changed is added as a partition and run; a failed date is retried; a date whose scans are gone "
        "leaves the partitions. Scans present on the first tick are history (backfill them).",
    )
    def upload_sensor(context: SensorEvaluationContext, lake: LakeResource):
        lk, cursor = lake.lake, uploads.Cursor.from_json(context.cursor)
        lk.reap_stale_temps(pa.project)  # the sensor writes to the lake too (retirements, records of strays)
        listing = uploads.observe_lake(lk, pa.project, frozenset(lk.withdrawals(pa.project).values()))
        names = uploads.to_hash(listing, cursor, limits)
        if lk.storage.is_local:
            listing = uploads.with_hashes(listing, names, lambda n: sha256_file(lk.scans_dir(pa.project) / n))
        else:  # from the bucket: the cache's copy (a date run then finds it there)
            listing = uploads.with_hashes(listing, names, lambda n: lk.sha256_of(f"{LANDING}/{pa.project}/scans/{n}"))
        decision = uploads.decide(
            listing,
            cursor,
            set(context.instance.get_dynamic_partitions(pa.partitions_def.name)),
            inputs_present=all(context.instance.get_latest_materialization_event(k) for k in pa.design_keys),
            outcomes=run_outcomes(context.instance, cursor.awaited() if cursor else {}, name),
            limits=limits,
        )
        for line in decision.log_lines:
            context.log.warning(line)
        with contextlib.suppress(LakeError, OSError):  # files that are no scans (a README.md): into the lineage
            lk.record_unread(pa.project)
        tags = {TAG_PROJECT: pa.project, TAG_TRIGGER: "upload-sensor"}
        runs = [  # the selection named too: the run records say what it materializes (roll-up sensor, locks)
            dg.RunRequest(
                run_key=r.run_key,
                job_name=jobs[role[r.what]].name,
                partition_key=r.partition,
                asset_selection=selection[r.what],
                tags=tags,
            )
            for r in decision.requests
            if not (r.what == uploads.ROLLUPS and r.run_key.startswith(FAILED_ROLLUPS))
        ]
        parts = [pa.partitions_def.build_add_request(list(decision.add_partitions))] if decision.add_partitions else []
        if decision.remove_partitions:
            parts.append(pa.partitions_def.build_delete_request(list(decision.remove_partitions)))
            for date in decision.remove_partitions:  # its results leave assets/ for the archive, in lineage
                with contextlib.suppress(LakeError):  # a key that is no date (added in the UI) has no files
                    lk.retire(pa.project, date, "its scans were deleted from landing")
        return dg.SensorResult(
            run_requests=runs,
            dynamic_partitions_requests=parts,
            cursor=decision.cursor.to_json(),
            skip_reason=None if runs else decision.skip_reason,
        )

    return upload_sensor
