"""The roll-up sensor on real run records of a toy project: the roll-ups once after date runs end (failed ones
included), not while any upstream run is active, not again after a roll-up run; which runs count."""

from __future__ import annotations

import types

import dagster as dg
import pytest

from progress_pipeline.orchestration import rollups

PREFIX = "toy"


def key(name: str) -> dg.AssetKey:
    return dg.AssetKey([PREFIX, name])


@dg.asset(key=key("raw_poc"), config_schema={"fail": dg.Field(bool, default_value=False)})
def raw_poc(context):
    if context.op_execution_context.op_config["fail"]:
        raise dg.Failure("scan date refused")
    return 1


@dg.asset(key=key("poc_table"), deps=[key("raw_poc")])
def poc_table():
    return 2


TOY = types.SimpleNamespace(
    project="toy-bridge",
    prefix=PREFIX,
    design_keys=[key("registration_settings")],
    date_keys=[key("raw_poc")],
    key=key,
)
JOBS = {
    "toy-bridge": {
        "inputs": "toy_project_inputs_job",
        "dates": "toy_scan_dates_job",
        "inputs_and_date": "toy_inputs_and_date_job",
        "rollups": "toy_rollups_job",
    }
}
ROLLUPS_JOB = dg.define_asset_job("toy_rollups_job", selection=[key("poc_table")])
DEFS = dg.Definitions(
    assets=[raw_poc, poc_table],
    jobs=[dg.define_asset_job("toy_scan_dates_job", selection=[key("raw_poc")]), ROLLUPS_JOB],
)


@pytest.fixture
def instance():
    with dg.instance_for_test() as inst:
        yield inst


def tick(instance, cursor):
    sensor = rollups.rollup_sensor([TOY], JOBS, [ROLLUPS_JOB], minimum_interval_seconds=1)
    result = sensor(dg.build_sensor_context(instance=instance, cursor=cursor))
    return [r.run_key for r in result.run_requests or []], result.cursor


def date_run(instance, fail=False):
    result = DEFS.resolve_job_def("toy_scan_dates_job").execute_in_process(
        instance=instance, raise_on_error=False, run_config={"ops": {"toy__raw_poc": {"config": {"fail": fail}}}}
    )
    return result.run_id


def test_roll_ups_once_after_each_change_failed_dates_included(instance):
    keys, cursor = tick(instance, None)
    assert keys == []
    ok = date_run(instance)
    keys, cursor = tick(instance, cursor)
    assert keys == [f"rollups:{ok}"]
    assert tick(instance, cursor)[0] == []  # requested once, not on every tick
    failed = date_run(instance, fail=True)
    assert instance.get_run_by_id(failed).status == dg.DagsterRunStatus.FAILURE
    keys, cursor = tick(instance, cursor)
    assert keys == [f"rollups:{failed}"]  # a failed date rolls up at once (dates_missing lists it)


def test_roll_ups_wait_for_active_upstream_runs_and_skip_after_a_roll_up_run(instance):
    _, cursor = tick(instance, None)
    active = instance.add_run(
        dg.DagsterRun(job_name="toy_scan_dates_job", run_id="a" * 32, status=dg.DagsterRunStatus.STARTED)
    )
    date_run(instance)
    keys, cursor = tick(instance, cursor)
    assert keys == []  # another date of the project is still running
    instance.report_run_failed(active)
    keys, cursor = tick(instance, cursor)
    assert keys == [f"rollups:{active.run_id}"]  # the last one to end: one roll-up for both
    date_run(instance)
    DEFS.resolve_job_def("toy_rollups_job").execute_in_process(instance=instance)  # the CLI's roll-ups, say
    assert tick(instance, cursor)[0] == []


def test_which_runs_count():
    keys = rollups.ProjectKeys.of(TOY, JOBS["toy-bridge"])
    assert rollups.classify(keys, "toy_scan_dates_job", None) == rollups.UPSTREAM
    assert rollups.classify(keys, "toy_project_inputs_job", None) == rollups.UPSTREAM
    assert rollups.classify(keys, "toy_inputs_and_date_job", None) == rollups.UPSTREAM  # the upload sensor's first
    assert rollups.classify(keys, "toy_rollups_job", None) == rollups.ROLLUP
    assert rollups.classify(keys, "__ASSET_JOB", {key("raw_poc")}) == rollups.UPSTREAM  # the UI's Materialize
    assert rollups.classify(keys, "__ASSET_JOB", {key("raw_poc"), key("poc_table")}) == rollups.ROLLUP
    assert rollups.classify(keys, "__ASSET_JOB", {dg.AssetKey(["other", "raw_poc"])}) is None
    assert rollups.classify(keys, "progress_pipeline_scan_cadence_job", None) is None
