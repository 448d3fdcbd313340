"""The Dagster assets, materialized in-process (ephemeral instances) against temp lakes: the CLI's `run` path,
the Parquet files and their key-value metadata, lineage rows, failed dates, the runs and checks in the instance."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import dagster as dg
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from progress_pipeline.config import DEFAULT_METHOD
from progress_pipeline.io.lake import LINEAGE_SCHEMA, Lake
from progress_pipeline.io.project import load_project
from progress_pipeline.io.scans import read_scan, write_las
from progress_pipeline.orchestration.assets import (
    DATE_ASSETS,
    DESIGN_ASSETS,
    ROLLUP_ASSETS,
    code_version,
    project_assets,
)
from progress_pipeline.orchestration.instance import SHIPPED_CONFIG, open_instance
from progress_pipeline.orchestration.resources import PipelineSettings
from progress_pipeline.orchestration.runner import (
    QUIET,
    materialize_project,
    read_result,
    read_transforms,
    read_virtual_cloud,
    run_resources,
)
from progress_pipeline.stages import virtual_cloud
from progress_pipeline.tools.cli import main
from progress_pipeline_tests.builders import GEOREF, make_project, read_csv

NAME = "tiny-bridge"
DATES = ["2018-07-01", "2018-07-15"]


def sha256(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    """`progress-pipeline run PROJECT --lake LAKE --export OUT` on the tiny project, once for the module."""
    base = tmp_path_factory.mktemp("orch")
    root = make_project(base / "tiny")
    lake, out = base / "lake", base / "out"
    assert main(["run", str(root), "--lake", str(lake), "--export", str(out)]) == 0
    return root, Lake(lake), out


@pytest.fixture
def lake_copy(ran, tmp_path):
    """A private copy of the module's lake, for tests that add to it."""
    _, lake, _ = ran
    shutil.copytree(lake.root, tmp_path / "lake")
    return Lake(tmp_path / "lake")


@pytest.fixture
def root_copy(ran, tmp_path):
    """A private copy of the module's project folder (new files, not links into the lake)."""
    root, _, _ = ran
    return Path(shutil.copytree(root, tmp_path / "project"))


def test_cli_output_comes_from_the_lakes_roll_ups(ran):
    _root, lake, out = ran
    from_lake = read_result(lake, NAME)
    exported = pd.read_csv(out / "poc.csv")
    assert list(exported["element"]) == list(from_lake.poc["element"])
    np.testing.assert_allclose(exported["poc"], from_lake.poc["poc"].astype(float))
    rows = read_csv(out / "poc.csv")
    assert list(rows[0])[:7] == ["element", "scan_date", "poc", "poc_raw", "planned_poc", "difference", "detected"]
    assert len(rows) == 8
    assert [r["scan_date"] for r in read_csv(out / "registration.csv")] == DATES


def test_landing_copy_is_byte_identical_and_every_asset_is_in_the_lake(ran):
    root, lake, _ = ran
    landing = lake.landing_dir(NAME)
    for src in [p for p in root.rglob("*") if p.is_file()]:
        assert sha256(landing / src.relative_to(root)) == sha256(src)
        # scans as hard links (no bytes copied); the inputs people edit in place as copies
        assert (landing / src.relative_to(root)).samefile(src) == (src.parent.name == "scans")
    for asset in DESIGN_ASSETS + ROLLUP_ASSETS:
        assert lake.has_asset(lake.asset_rel(NAME, asset)), asset
    for asset in DATE_ASSETS:
        assert lake.asset_partitions(NAME, asset) == DATES, asset
    assert not [p for p in lake.root.rglob("*") if p.name.startswith(".") and p.name.endswith(".tmp")]  # no temp files


def test_clouds_are_exact_integers_on_the_grid_with_labels_and_files_name_their_producer(ran):
    root, lake, _ = ran
    for rel, kind in (
        (lake.asset_rel(NAME, "virtual_cloud"), "double"),
        (lake.asset_rel(NAME, "segments", DATES[0]), "double"),
    ):
        schema = pq.read_schema(lake.abspath(rel))
        assert all(str(schema.field(c).type) == kind for c in "xyz")
        assert str(schema.field("label").type) == "int16" and "element" in schema.names
        provenance = json.loads(schema.metadata[b"progress_pipeline.provenance"])
        assert provenance["code_version"] == code_version() and provenance["run_id"]
        assert (
            provenance["parameters"]["method"] == DEFAULT_METHOD
            and provenance["parameters"]["sampling"]["spacing"] == 0.06
        )
        assert any(f.startswith(f"landing/{NAME}/design/") for f in provenance["sources"])
    as_built = pq.read_schema(lake.abspath(lake.asset_rel(NAME, "as_built_cloud", DATES[0])))
    assert all(str(as_built.field(c).type) == "int32" for c in "XYZ")  # the LAS files' own integers
    sources = json.loads(as_built.metadata[b"progress_pipeline.provenance"])["sources"]
    assert {f for f in sources if "/scans/" in f} == {
        f"landing/{NAME}/scans/2018-07-01_pass1.las",
        f"landing/{NAME}/scans/2018-07-01_pass2.laz",
    }
    # exact round trip: the stored virtual cloud is the one the pipeline builds
    stored = read_virtual_cloud(lake, NAME)
    project = load_project(root)
    fresh = virtual_cloud(project.elements, project.config)
    assert np.array_equal(stored.points, fresh.points) and np.array_equal(stored.labels, fresh.labels)
    assert stored.names == fresh.names and np.array_equal(stored.normals, fresh.normals)


def test_registered_cloud_is_stored_as_its_transform_not_as_points(ran):
    _, lake, _ = ran
    stored = lake.read_asset(lake.asset_rel(NAME, "registered_cloud", DATES[1]))
    assert stored.table.num_rows == 16 and stored.data["derived_from"] == "virtual_cloud"
    (transform,) = read_transforms(lake, NAME, [DATES[1]]).values()
    np.testing.assert_array_equal(stored.table.column("transform").to_numpy().reshape(4, 4), transform)


def test_lineage_has_one_row_per_materialization_and_answers_who_produced_the_poc(ran):
    root, lake, _ = ran
    lineage = pd.read_parquet(lake.root / "lineage")  # the documented one-liner's first half
    assert list(lineage.columns) == LINEAGE_SCHEMA.names
    assert len(lineage) == len(DESIGN_ASSETS) + len(DATES) * len(DATE_ASSETS) + len(ROLLUP_ASSETS)
    assert set(zip(lineage.asset, lineage.partition.fillna(""))) == (
        {(a, "") for a in DESIGN_ASSETS + ROLLUP_ASSETS} | {(a, d) for a in DATE_ASSETS for d in DATES}
    )
    for row in lineage.itertuples():  # every output hash is the file's
        assert sha256(lake.abspath(row.output_file)) == row.output_hash
    poc = lineage.query("asset_key == 'tiny_bridge/poc_table'").sort_values("materialized_at").iloc[-1]
    scans = sorted(f for f in poc.source_files if "/scans/" in f)
    assert scans == sorted(f"landing/{NAME}/scans/{p.name}" for p in (root / "scans").iterdir())
    hashes = dict(zip(poc.source_files, poc.source_hashes))
    for f in scans:
        assert hashes[f] == sha256(lake.abspath(f))
    assert list(poc.upstream_code_versions) == [code_version()] and poc.code_version == code_version()
    assert json.loads(poc.parameters)["thresholds"]["match"] == 0.07
    # a date's raw POC names the upstream files it read, with the hashes they were written with
    raw = lineage.query("asset == 'raw_poc' and partition == '2018-07-15'").iloc[-1]
    written = dict(zip(lineage.output_file, lineage.output_hash))
    assert f"assets/{NAME}/segments/2018-07-15.parquet" in raw.input_files
    for f, h in zip(raw.input_files, raw.input_hashes):
        assert written[f] == h


def test_a_changed_scan_is_refused_with_one_line_and_landing_is_untouched(ran, tmp_path, capsys):
    root, lake, _ = ran
    other = tmp_path / "changed"
    shutil.copytree(root, other)
    scan = other / "scans" / f"{DATES[0]}_pass1.las"
    points = read_scan(scan, 1.0, GEOREF[:3, 3])[1000:]
    scan.unlink()  # the folder's file is a hard link into the lake's landing area: write a new file
    write_las(scan, points, GEOREF[:3, 3])
    before = sha256(lake.landing_dir(NAME) / "scans" / scan.name)
    assert main(["run", str(other), "--lake", str(lake.root)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and scan.name in err and "never modified" in err and "withdraw" in err
    assert sha256(lake.landing_dir(NAME) / "scans" / scan.name) == before
    assert lake.register_project(root, NAME) == []  # the same folder again adds nothing


def test_a_revised_schedule_replans_and_the_lake_keeps_the_earlier_one(lake_copy, root_copy, capsys):
    """Project inputs other than scans are the folder's: a revised schedule.csv replaces the landing copy (the
    earlier one moved, unmodified, under withdrawn/ with a lineage row), and the plan is computed again."""
    lake, root = lake_copy, root_copy
    old_schedule = sha256(lake.landing_dir(NAME) / "schedule.csv")
    planned_before = read_result(lake, NAME).poc.set_index(["element", "scan_date"])["planned_poc"]
    schedule = pd.read_csv(root / "schedule.csv")
    (root / "schedule.csv").unlink()  # a new file, as an editor saving it writes one
    schedule.loc[(schedule["element"] == "Deck") & (schedule["date"] == "2018-07-01"), "planned_poc"] = 30
    schedule.to_csv(root / "schedule.csv", index=False)
    assert main(["run", str(root), "--lake", str(lake.root), "--no-report"]) == 0
    err = capsys.readouterr().err
    assert "schedule.csv revised" in err and "withdrawn/" in err
    kept = list((lake.landing_dir(NAME) / "withdrawn").rglob("schedule.csv"))
    assert len(kept) == 1 and sha256(kept[0]) == old_schedule
    assert sha256(lake.landing_dir(NAME) / "schedule.csv") == sha256(root / "schedule.csv")
    planned_after = read_result(lake, NAME).poc.set_index(["element", "scan_date"])["planned_poc"]
    assert planned_before["Deck", "2018-07-01"] == 50 and planned_after["Deck", "2018-07-01"] == 30
    assert planned_after.drop(("Deck", "2018-07-01")).equals(planned_before.drop(("Deck", "2018-07-01")))
    rows = lake.read_lineage(NAME, assets=["withdrawn"])
    assert list(rows["source_hashes"].iloc[-1]) == [old_schedule]
    assert lake.verify(NAME) == []  # the kept file checks against its row


def test_a_failed_date_stays_visible_and_does_not_block_the_roll_up(lake_copy):
    lake = lake_copy
    write_las(
        lake.scans_dir(NAME) / "2018-07-20.las",
        np.random.default_rng(0).uniform(0, 10, (5000, 3)),
        GEOREF[:3, 3] + [9000.0, 0, 0],
    )
    instance = dg.DagsterInstance.ephemeral()
    out = materialize_project(lake, NAME, instance, dates=["2018-07-20"])
    (failed,) = out.failed
    assert failed.date == "2018-07-20" and "2018-07-20.las" in failed.error and "\n" not in failed.error
    assert out.rollup_error is None
    run = instance.get_run_by_id(failed.run_id)
    assert run.status == dg.DagsterRunStatus.FAILURE and run.tags["dagster/partition"] == "2018-07-20"
    stored = lake.read_asset(lake.asset_rel(NAME, "poc_table"))
    assert stored.data["dates"] == DATES and stored.data["dates_missing"] == ["2018-07-20"]
    assert sorted(stored.to_pandas()["scan_date"].unique()) == DATES
    assert not lake.has_asset(lake.asset_rel(NAME, "as_built_cloud", "2018-07-20"))


def test_cli_runs_are_recorded_in_the_lakes_instance_under_the_projects_jobs_with_their_checks(ran):
    """`run` records into <lake>/.dagster (no DAGSTER_HOME in tests): one run per job, with the code location's
    origin (the UI files them under their job and re-executes them) and the lake in their run config; the asset
    checks ran with them."""
    _, lake, _ = ran
    with open_instance(lake.root) as instance:
        runs = instance.get_runs()
        jobs = sorted((r.job_name, r.tags.get("dagster/partition")) for r in runs)
        assert jobs == [
            ("tiny_bridge_project_inputs_job", None),
            ("tiny_bridge_rollups_job", None),
            ("tiny_bridge_scan_dates_job", DATES[0]),
            ("tiny_bridge_scan_dates_job", DATES[1]),
        ]
        for r in runs:
            assert r.status == dg.DagsterRunStatus.SUCCESS
            assert r.remote_job_origin.repository_origin.code_location_origin.location_name == "progress_pipeline"
            assert r.run_config["resources"]["lake"]["config"]["root"] == str(lake.root.absolute())
        evaluations = {}
        for r in runs:
            for entry in instance.all_logs(r.run_id, of_type=dg.DagsterEventType.ASSET_CHECK_EVALUATION):
                ev = entry.dagster_event.event_specific_data
                evaluations[(ev.check_name, r.tags.get("dagster/partition"))] = ev
    assert (lake.root / ".dagster" / "dagster.yaml").read_text() == SHIPPED_CONFIG.read_text()
    for date in DATES:
        reg = evaluations[("registration_quality", date)]
        assert reg.passed and reg.metadata["rmse_m"].value < 0.02 and reg.metadata["points_matched"].value > 500
        # the tiny bridge's parapet is never built nor seen: occluded, confidence 0, flagged (a warning)
        confidence = evaluations[("coverage_confidence", date)]
        assert not confidence.passed and confidence.severity == dg.AssetCheckSeverity.WARN
        assert "Parapet_W: 0.00 of its faces seen (occluded)" in confidence.metadata["problems"].value
    assert evaluations[("rules_consistency", None)].passed
    assert evaluations[("scan_cadence", None)].passed  # no cadence in the tiny project.toml


def test_method_override_is_captured_by_registration_settings(lake_copy):
    lake = lake_copy
    pa = project_assets(NAME)
    resources = run_resources(lake, method="coverage")
    assert dg.materialize(
        pa.assets,
        selection=pa.design_keys,
        resources=resources,
        instance=dg.DagsterInstance.ephemeral(),
        run_config=QUIET,
    ).success
    settings = lake.read_asset(lake.asset_rel(NAME, "registration_settings"))
    assert settings.data["method"] == "coverage" and settings.data["config"]["method"] == "coverage"
    resources["pipeline_settings"] = PipelineSettings(method="nope")
    bad = dg.materialize(
        pa.assets,
        selection=pa.design_keys,
        resources=resources,
        instance=dg.DagsterInstance.ephemeral(),
        run_config=QUIET,
        raise_on_error=False,
    )
    assert not bad.success
    (failure,) = [e for e in bad.all_events if e.is_step_failure]
    assert "unknown method 'nope'" in failure.step_failure_data.user_failure_data.description


def test_progress_report_asset_writes_the_index_and_pages_into_the_lake(ran):
    _, lake, _ = ran
    listing = lake.read_asset(lake.asset_rel(NAME, "progress_report")).to_pandas()
    index = lake.root / listing.set_index("name").loc["index", "file"]
    html = index.read_text()
    assert "Abutment_S" in html and "Parapet_W" in html and "http://" not in html and "https://" not in html
    for _, row in listing.iterrows():  # every listed file exists with the recorded content hash
        assert sha256(lake.root / row["file"]) == row["sha256"]
    assert {f"report:{d}" for d in DATES} <= set(listing["name"])


def test_the_headline_pictures_are_drawn_once_for_the_ui_and_the_report(tiny_project, tmp_path, monkeypatch):
    """poc_table draws the heat map, difference map and S-curve for the UI; progress_report, on the same table,
    copies those bytes into the report instead of drawing them a second time."""
    from progress_pipeline.report import plots

    drawn = []

    def counting(real):
        def draw(*args, **kwargs):
            drawn.extend(Path(a).name for a in args if isinstance(a, Path))  # date pages draw "so far" maps too
            return real(*args, **kwargs)

        return draw

    for name in ("heat_map_png", "difference_map_png", "s_curve_png"):
        monkeypatch.setattr(plots, name, counting(getattr(plots, name)))
    lake = tmp_path / "lake"
    assert main(["run", str(tiny_project), "--lake", str(lake)]) == 0
    headline = [n for n in drawn if n in ("heat_map.png", "difference_map.png", "s_curve.png")]
    assert sorted(headline) == ["difference_map.png", "heat_map.png", "s_curve.png"]
    ui, report = lake / "reports" / NAME / "dagster", lake / "reports" / NAME / "report"
    for png in ("heat_map.png", "difference_map.png", "s_curve.png"):
        assert (report / png).read_bytes() == (ui / png).read_bytes()
