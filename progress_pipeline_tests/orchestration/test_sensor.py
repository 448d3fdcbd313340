"""The upload sensor, ticked by hand with build_sensor_context over a temp landing folder (no pipeline runs)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import dagster as dg
import pytest

from progress_pipeline.orchestration.assets import project_assets
from progress_pipeline.orchestration.resources import LakeResource
from progress_pipeline.orchestration.sensors import scan_upload_sensor

PROJECT = "mini-bridge"


class Landing:
    """A landing project folder plus an instance and the sensor's cursor, ticked one call at a time."""

    def __init__(self, lake: Path, **sensor_kwargs):
        self.lake = lake
        self.scans = lake / "landing" / PROJECT / "scans"
        self.scans.mkdir(parents=True)
        (lake / "landing" / PROJECT / "project.toml").write_text(f'name = "{PROJECT}"\n')
        self.pa = project_assets(PROJECT)
        self.sensor = scan_upload_sensor(self.pa, **sensor_kwargs)
        self.instance = dg.DagsterInstance.ephemeral()
        self.cursor: str | None = None
        self.clock = 1_700_000_000

    def write(self, name: str, data: bytes, *, tick_mtime: bool = True) -> Path:
        path = self.scans / name
        path.write_bytes(data)
        if tick_mtime:  # distinct mtimes, whatever the file system's timestamp resolution
            self.clock += 10
            os.utime(path, (self.clock, self.clock))
        return path

    def tick(self) -> dg.SensorResult:
        context = dg.build_sensor_context(
            instance=self.instance, cursor=self.cursor, resources={"lake": LakeResource(root=str(self.lake))}
        )
        result = self.sensor(context)
        for request in result.dynamic_partitions_requests or []:  # what the daemon does with them
            self.instance.add_dynamic_partitions(request.partitions_def_name, list(request.partition_keys))
        self.cursor = result.cursor
        return result

    def design_materialized(self) -> None:
        for key in self.pa.design_keys:
            self.instance.report_runless_asset_event(dg.AssetMaterialization(key))

    @property
    def partitions(self) -> list[str]:
        return sorted(self.instance.get_dynamic_partitions(self.pa.partitions_def.name))


def dates(result: dg.SensorResult) -> list[str]:
    return [r.partition_key for r in result.run_requests or []]


@pytest.fixture
def landing(tmp_path) -> Landing:
    return Landing(tmp_path / "lake")


@pytest.fixture
def started(landing) -> Landing:
    """The sensor has ticked once over an empty landing folder and the design assets are materialized."""
    landing.tick()
    landing.design_materialized()
    return landing


def test_first_tick_registers_history_without_running(landing):
    for day in ("2018-06-01", "2018-06-08", "2018-06-15"):
        landing.write(f"{day}_pass1.las", b"a" * 100)
        landing.write(f"{day}_pass2.laz", b"b" * 100)
    first = landing.tick()
    assert not first.run_requests
    assert landing.partitions == ["2018-06-01", "2018-06-08", "2018-06-15"]
    assert "backfill" in first.skip_reason.skip_message
    for _ in range(3):  # nothing happens later either: history waits for a deliberate backfill
        assert not landing.tick().run_requests


def test_new_complete_file_requests_only_its_date(landing):
    landing.write("2018-06-01.las", b"old")
    landing.tick()  # history
    landing.design_materialized()
    landing.write("2018-06-08_pass1.las", b"x" * 1000)
    assert not landing.tick().run_requests  # just appeared: not yet known to be complete
    result = landing.tick()  # unchanged over two ticks: complete
    assert dates(result) == ["2018-06-08"]
    request = result.run_requests[0]
    assert set(request.asset_selection) == set(landing.pa.date_keys)  # the date's assets, not the roll-ups
    assert request.run_key.startswith("2018-06-08:")
    assert landing.partitions == ["2018-06-01", "2018-06-08"]
    assert not landing.tick().run_requests  # the same file seen again does nothing


@pytest.mark.usefixtures("started")
def test_partial_upload_waits_until_stable_and_part_files_are_ignored(landing):
    landing.write("2018-06-08.las.part", b"p" * 10)  # an uploader's temp name: never looked at
    landing.write("2018-06-08.las", b"y" * 10)
    landing.tick()
    landing.write("2018-06-08.las", b"y" * 20)  # still growing
    assert not landing.tick().run_requests
    landing.write("2018-06-08.las", b"y" * 30)
    assert not landing.tick().run_requests
    assert dates(landing.tick()) == ["2018-06-08"]  # stable now
    state = json.loads(landing.cursor)
    assert "2018-06-08.las.part" not in state["files"]


@pytest.mark.usefixtures("started")
def test_date_waits_for_all_its_passes(landing):
    landing.write("2018-06-08_pass1.las", b"1" * 10)
    landing.tick()
    landing.write("2018-06-08_pass2.las", b"2" * 10)  # second pass arrives while the first is stable
    assert not landing.tick().run_requests
    result = landing.tick()
    assert dates(result) == ["2018-06-08"]


@pytest.mark.usefixtures("started")
def test_duplicate_and_touched_files_do_nothing_changed_file_reruns(landing):
    landing.write("2018-06-08.las", b"v1" * 50)
    landing.tick()
    first = landing.tick().run_requests[0]
    landing.write("2018-06-08.las", b"v1" * 50)  # same bytes again (re-upload / touch: new mtime)
    landing.tick()
    assert not landing.tick().run_requests
    landing.write("2018-06-08.las", b"v2" * 50)  # same size, new content
    landing.tick()
    rerun = landing.tick().run_requests
    assert [r.partition_key for r in rerun] == ["2018-06-08"]
    assert rerun[0].run_key != first.run_key


def test_historical_file_changed_later_reruns_its_date(landing):
    landing.write("2018-06-01.las", b"old")
    landing.tick()
    landing.design_materialized()
    landing.write("2018-06-01.las", b"corrected")
    landing.tick()
    assert dates(landing.tick()) == ["2018-06-01"]


def test_work_per_tick_is_capped(tmp_path):
    landing = Landing(tmp_path / "lake", max_dates_per_tick=2)
    landing.tick()
    landing.design_materialized()
    for day in range(1, 7):
        landing.write(f"2018-07-{day:02d}.las", bytes([day]) * 10)
    landing.tick()
    seen = []
    for _ in range(4):
        batch = dates(landing.tick())
        assert len(batch) <= 2
        seen += batch
    assert seen == [f"2018-07-{d:02d}" for d in range(1, 7)]


def test_first_run_of_a_project_includes_its_unpartitioned_assets_and_others_wait(landing):
    landing.tick()
    landing.write("2018-06-08.las", b"a")
    landing.write("2018-06-15.las", b"b")
    landing.tick()
    result = landing.tick()
    assert dates(result) == ["2018-06-08"]
    assert set(result.run_requests[0].asset_selection) == set(landing.pa.design_keys + landing.pa.date_keys)
    assert landing.partitions == ["2018-06-08", "2018-06-15"]  # the waiting date is visible already
    assert not landing.tick().run_requests  # project inputs not materialized yet: 06-15 waits
    landing.design_materialized()
    assert dates(landing.tick()) == ["2018-06-15"]


def test_date_uploaded_after_project_inputs_failed_tries_them_again(landing):
    # coarse = "auto" can refuse a project with too little evidence; a later scan is more evidence.
    landing.tick()
    landing.write("2018-06-08.las", b"a")
    landing.tick()
    assert set(landing.tick().run_requests[0].asset_selection) == set(landing.pa.design_keys + landing.pa.date_keys)
    assert not landing.tick().run_requests  # that run failed: nothing materialized, nothing new to try with
    landing.write("2018-06-15.las", b"b")
    landing.tick()
    result = landing.tick()
    assert dates(result) == ["2018-06-15"]
    assert set(result.run_requests[0].asset_selection) == set(landing.pa.design_keys + landing.pa.date_keys)


@pytest.mark.usefixtures("started")
def test_changed_project_files_refresh_the_unpartitioned_assets(landing):
    toml = landing.lake / "landing" / PROJECT / "project.toml"
    toml.write_text(f'name = "{PROJECT}"\nunits = "m"\n')
    landing.tick()
    result = landing.tick()
    assert [set(r.asset_selection) for r in result.run_requests] == [set(landing.pa.design_keys)]
    assert result.run_requests[0].partition_key is None
    assert not landing.tick().run_requests


@pytest.mark.usefixtures("started")
def test_odd_names_are_ignored(landing):
    for name in ("notes.txt", "README.md", "pass1.las", "2018-13-45.las", "2018-06-08.las.bak"):  # near misses
        landing.write(name, b"x" * 10)
    landing.tick()
    result = landing.tick()
    assert not result.run_requests
    assert landing.partitions == []


@pytest.mark.usefixtures("started")
def test_removed_pass_reruns_its_date(landing):
    landing.write("2018-06-08_pass1.las", b"1")
    landing.write("2018-06-08_pass2.las", b"2")
    landing.tick()
    assert dates(landing.tick()) == ["2018-06-08"]
    (landing.scans / "2018-06-08_pass2.las").unlink()
    assert dates(landing.tick()) == ["2018-06-08"]
    assert not landing.tick().run_requests
