"""The upload sensor's Dagster wrapper, ticked by hand with build_sensor_context over a real temp landing folder
(the decision's rules are tested without Dagster in test_uploads.py): what it reads from the file system and
the instance, and what it hands Dagster."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import dagster as dg
import pandas as pd
import pytest

from progress_pipeline.io import _atomic as atomic
from progress_pipeline.io.lake import Lake
from progress_pipeline.orchestration import sensors
from progress_pipeline.orchestration.assets import project_assets
from progress_pipeline.orchestration.resources import LakeResource
from progress_pipeline.orchestration.sensors import scan_upload_sensor

PROJECT = "mini-bridge"


class Landing:
    """A landing project folder plus an instance and the sensor's cursor, ticked one call at a time."""

    def __init__(self, lake: Path):
        self.lake = lake
        self.scans = lake / "landing" / PROJECT / "scans"
        self.scans.mkdir(parents=True)
        (lake / "landing" / PROJECT / "project.toml").write_text(f'name = "{PROJECT}"\n')
        self.pa = project_assets(PROJECT)
        self.sensor = scan_upload_sensor(self.pa)
        self.instance = dg.DagsterInstance.ephemeral()
        self.cursor: str | None = None
        self.clock = 1_700_000_000
        self.logged: list[str] = []

    def write(self, name: str, data: bytes, mtime: int | None = None) -> Path:
        path = self.scans / name
        path.write_bytes(data)
        self.clock += 10
        os.utime(path, ns=((mtime or self.clock) * 10**9,) * 2)
        return path

    def tick(self) -> dg.SensorResult:
        context = dg.build_sensor_context(
            instance=self.instance, cursor=self.cursor, resources={"lake": LakeResource(root=str(self.lake))}
        )
        result = self.sensor(context)
        for request in result.dynamic_partitions_requests or []:  # what the daemon does with them
            if isinstance(request, dg.AddDynamicPartitionsRequest):
                self.instance.add_dynamic_partitions(request.partitions_def_name, list(request.partition_keys))
            else:
                for key in request.partition_keys:
                    self.instance.delete_dynamic_partition(request.partitions_def_name, key)
        self.cursor = result.cursor
        return result

    def inputs_materialized(self) -> None:
        for key in self.pa.design_keys:
            self.instance.report_runless_asset_event(dg.AssetMaterialization(key))

    def finish(self, request: dg.RunRequest, ok: bool) -> None:
        """A run of ``request`` ends in the instance (as the daemon's would, with the sensor's run key)."""

        @dg.asset(name="stand_in")
        def stand_in():
            if not ok:
                raise dg.Failure("failed on purpose")

        tags = {"dagster/run_key": request.run_key, "dagster/sensor_name": self.sensor.name}
        dg.materialize([stand_in], instance=self.instance, tags=tags, raise_on_error=False)

    @property
    def partitions(self) -> list[str]:
        return sorted(self.instance.get_dynamic_partitions(self.pa.partitions_def.name))


def dates(result: dg.SensorResult) -> list[str]:
    return [r.partition_key for r in result.run_requests or [] if r.partition_key]


@pytest.fixture
def landing(tmp_path) -> Landing:
    landing = Landing(tmp_path / "lake")
    landing.tick()  # the first tick: nothing there, nothing is history
    landing.inputs_materialized()
    return landing


def test_new_complete_upload_adds_its_partition_and_requests_its_date_assets(landing):
    landing.write("2018-06-08_pass1.las", b"x" * 1000)
    assert not landing.tick().run_requests  # just appeared
    result = landing.tick()
    (request,) = result.run_requests
    assert request.partition_key == "2018-06-08" and set(request.asset_selection) == set(landing.pa.date_keys)
    assert request.job_name == "mini_bridge_scan_dates_job"  # a named job: the UI can re-execute it
    assert request.tags[sensors.TAG_PROJECT] == PROJECT
    assert landing.partitions == ["2018-06-08"]


def test_a_projects_first_scan_runs_its_inputs_and_the_date_in_one_named_job(tmp_path):
    landing = Landing(tmp_path / "lake")
    landing.tick()  # no inputs materialized in this instance yet
    landing.write("2018-06-08.las", b"a")
    landing.tick()
    (request,) = landing.tick().run_requests
    assert request.job_name == "mini_bridge_inputs_and_date_job" and request.partition_key == "2018-06-08"
    assert set(request.asset_selection) == set(landing.pa.design_keys + landing.pa.date_keys)
    (landing.lake / "landing" / PROJECT / "project.toml").write_text(f'name = "{PROJECT}"\n# edited\n')
    landing.inputs_materialized()
    landing.tick()  # changed: acted on once stable
    (inputs,) = landing.tick().run_requests
    assert inputs.job_name == "mini_bridge_project_inputs_job" and inputs.partition_key is None
    assert set(inputs.asset_selection) == set(landing.pa.design_keys)


def test_a_failed_run_in_the_instance_is_retried_and_its_roll_ups_are_left_to_the_roll_up_sensor(landing):
    landing.write("2018-06-08.las", b"a")
    landing.tick()
    (request,) = landing.tick().run_requests
    landing.finish(request, ok=False)
    retry = landing.tick()
    assert dates(retry) == ["2018-06-08"]
    # uploads.decide asks for the roll-ups at once; rollups.py's sensor runs them once the retry has ended too
    assert [r for r in retry.run_requests if not r.partition_key] == []


def test_a_stray_readme_is_a_warning_and_the_dates_still_run(landing):
    landing.write("README.md", b"notes")
    landing.write("2018-06-08.las", b"a")
    landing.tick()
    assert dates(landing.tick()) == ["2018-06-08"]
    # read by no step, its bytes are in the lineage all the same (verify finds an edit of it)
    readme = f"landing/{PROJECT}/scans/README.md"
    assert Lake(landing.lake).unread_files(PROJECT) == {readme: hashlib.sha256(b"notes").hexdigest()}
    assert Lake(landing.lake).verify(PROJECT) == []
    landing.write("README.md", b"NOTES")
    assert [m.file for m in Lake(landing.lake).verify(PROJECT)] == [readme]


def test_a_tick_removes_the_temp_files_killed_writers_left_in_its_project(landing):
    dead = subprocess.Popen([sys.executable, "-c", ""])
    dead.wait()
    stale = landing.scans / f".2018-06-08.las.{atomic._HOST}.{dead.pid}.abcdefgh.tmp"  # a killed upload's copy
    live = landing.scans / f".2018-06-09.las.{atomic._HOST}.{os.getpid()}.abcdefgh.tmp"  # a live writer's
    for path in (stale, live):
        path.write_bytes(b"half a scan")
    landing.tick()
    assert not stale.exists() and live.exists()


def test_a_different_file_with_the_same_size_and_mtime_is_noticed(landing):
    landing.write("2018-06-08.las", b"first", mtime=1_700_000_000)
    landing.tick()
    (request,) = landing.tick().run_requests
    landing.finish(request, ok=True)
    replacement = landing.scans / "new.tmp"  # written beside it, renamed over it: same size, same mtime
    replacement.write_bytes(b"other")
    os.utime(replacement, ns=(1_700_000_000 * 10**9,) * 2)
    os.replace(replacement, landing.scans / "2018-06-08.las")
    landing.tick()
    assert dates(landing.tick()) == ["2018-06-08"]


def test_a_file_vanishing_while_it_is_hashed_is_left_for_the_next_tick(landing, monkeypatch):
    landing.write("2018-06-08_pass1.las", b"1")
    landing.write("2018-06-08_pass2.las", b"2")
    landing.tick()

    real = sensors.sha256_file

    def vanish(path):
        if Path(path).name.endswith("pass2.las"):
            Path(path).unlink()  # deleted by the uploader just now
        return real(path)

    monkeypatch.setattr(sensors, "sha256_file", vanish)
    result = landing.tick()  # no FileNotFoundError out of the tick
    assert not result.run_requests and landing.partitions == ["2018-06-08"]
    monkeypatch.undo()
    landing.tick()
    assert dates(landing.tick()) == ["2018-06-08"]  # the pass left, complete


def test_a_broken_symbolic_link_is_named_and_not_run(landing):
    (landing.scans / "2018-06-08.las").symlink_to(landing.scans / "gone.las")
    landing.tick()
    result = landing.tick()
    assert not result.run_requests


def test_a_date_whose_files_are_deleted_leaves_the_partitions(landing):
    path = landing.write("2018-06-08.las", b"a")
    landing.tick()
    (request,) = landing.tick().run_requests
    landing.finish(request, ok=True)
    assert landing.partitions == ["2018-06-08"]
    result_file = landing.lake / "assets" / PROJECT / "raw_poc" / "2018-06-08.parquet"  # what the run wrote
    result_file.parent.mkdir(parents=True)
    result_file.write_bytes(b"the date's results")
    path.unlink()
    result = landing.tick()
    assert landing.partitions == []
    assert [set(r.asset_selection) for r in result.run_requests] == [set(landing.pa.rollup_keys)]
    assert [r.job_name for r in result.run_requests] == ["mini_bridge_rollups_job"]
    # its results left assets/ for the archive, with a lineage row saying why
    (retired,) = Lake(landing.lake).history(PROJECT, "raw_poc", "2018-06-08").itertuples()
    assert not result_file.exists() and pd.isna(retired.output_hash) and "deleted from landing" in retired.parameters
    assert (landing.lake / retired.version_file).read_bytes() == b"the date's results"
