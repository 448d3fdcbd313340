"""The code location: one asset group, partitions definition and sensor per landing project; workspace.yaml loads."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import dagster as dg

from progress_pipeline.orchestration.definitions import build_definitions

REPO = Path(__file__).resolve().parents[2]


def landing_project(lake: Path, name: str) -> None:
    folder = lake / "landing" / name
    (folder / "scans").mkdir(parents=True)
    (folder / "project.toml").write_text(f'name = "{name}"\n')


def test_one_group_prefix_partitions_and_sensor_per_project(tmp_path):
    lake = tmp_path / "lake"
    landing_project(lake, "truax-creek")
    landing_project(lake, "bridge-2")
    (lake / "landing" / "Not_A_Project").mkdir()  # bad name: ignored, never breaks the code location
    (lake / "landing" / "no-toml").mkdir()
    defs = build_definitions(lake)
    graph = defs.resolve_asset_graph()
    keys = {k.to_user_string() for k in graph.get_all_asset_keys()}
    assert {k.split("/")[0] for k in keys} == {"truax_creek", "bridge_2"}
    assert len(keys) == 2 * 15  # 15 assets per project
    groups = {graph.get(k).group_name for k in graph.get_all_asset_keys()}
    assert groups == {"truax_creek", "bridge_2"}
    names = {graph.get(k).partitions_def.name for k in graph.get_all_asset_keys() if graph.get(k).partitions_def}
    assert names == {"truax_creek_scan_dates", "bridge_2_scan_dates"}
    raw = graph.get(dg.AssetKey(["truax_creek", "raw_poc"]))
    assert isinstance(raw.partitions_def, dg.DynamicPartitionsDefinition)
    # roll-ups are run by the roll-up sensor, not by automation conditions (no hidden default automation sensor)
    assert all(graph.get(k).automation_condition is None for k in graph.get_all_asset_keys())
    sensors = {s.name: s for s in defs.sensors}
    assert set(sensors) == {
        "truax_creek_scan_upload_sensor",
        "bridge_2_scan_upload_sensor",
        "progress_pipeline_rollups",
        "progress_pipeline_alerts",
    }
    assert all(s.default_status == dg.DefaultSensorStatus.RUNNING for s in sensors.values())
    assert sorted(s.name for s in defs.schedules) == [
        "bridge_2_lake_checks_schedule",
        "progress_pipeline_scan_cadence",
        "truax_creek_lake_checks_schedule",
    ]
    jobs = {j.name for j in defs.jobs}
    for prefix in ("truax_creek", "bridge_2"):
        assert {
            f"{prefix}_scan_dates_job",
            f"{prefix}_project_inputs_job",
            f"{prefix}_inputs_and_date_job",
            f"{prefix}_rollups_job",
        } <= jobs
    assert defs.resolve_job_def("truax_creek_scan_dates_job").partitions_def.name == "truax_creek_scan_dates"
    assert defs.resources["lake"].root == str(lake.absolute())
    checks = {(k.asset_key.path[-1], k.name) for k in graph.asset_check_keys if k.asset_key.path[0] == "truax_creek"}
    lineage = {(k.path[-1], "matches_lineage") for k in graph.get_all_asset_keys() if k.path[0] == "truax_creek"}
    assert checks - lineage == {
        ("registration", "registration_quality"),
        ("raw_poc", "coverage_confidence"),
        ("poc_table", "rules_consistency"),
        ("poc_table", "scan_cadence"),
    }
    assert lineage <= checks  # every asset's files against their lineage (lineage_checks.py)


def test_assets_carry_owners_kinds_and_column_schemas(tmp_path):
    lake = tmp_path / "lake"
    landing_project(lake, "truax-creek")
    landing_project(lake, "bridge-2")
    toml = lake / "landing" / "bridge-2" / "project.toml"
    toml.write_text(toml.read_text() + '[monitoring]\nowners = ["team:structures", "site.lead@example.org"]\n')
    graph = build_definitions(lake).resolve_asset_graph()
    poc = graph.get(dg.AssetKey(["truax_creek", "poc_table"]))
    assert poc.owners == ["team:ops"] and {"parquet", "pandas"} <= set(poc.kinds)
    columns = [c.name for c in poc.metadata["dagster/column_schema"].columns]
    assert columns[:7] == ["element", "scan_date", "poc", "poc_raw", "planned_poc", "difference", "detected"]
    assert graph.get(dg.AssetKey(["bridge_2", "raw_poc"])).owners == ["team:structures", "site.lead@example.org"]
    assert "numpy" in graph.get(dg.AssetKey(["truax_creek", "as_built_cloud"])).kinds
    assert "html" in graph.get(dg.AssetKey(["truax_creek", "progress_report"])).kinds


def test_every_description_renders_as_written(tmp_path):
    """Dagster renders descriptions as markdown: an angle-bracket placeholder like <lake> would vanish as an HTML
    tag, so none may hold one (assets, checks, jobs, sensors, schedules)."""
    import re

    lake = tmp_path / "lake"
    landing_project(lake, "truax-creek")
    defs = build_definitions(lake)
    graph = defs.resolve_asset_graph()
    texts = [graph.get(k).description for k in graph.get_all_asset_keys()]
    texts += [graph.get_check_spec(k).description for k in graph.asset_check_keys]
    texts += [j.description for j in defs.jobs] + [s.description for s in [*defs.sensors, *defs.schedules]]
    assert all(texts) and len(texts) > 20
    for text in texts:
        assert not re.search(r"<[A-Za-z/]", text), text


def test_an_empty_lake_loads(tmp_path):
    defs = build_definitions(tmp_path / "nothing-here")
    assert not list(defs.resolve_asset_graph().get_all_asset_keys())


def test_workspace_yaml_loads_with_dagster_definitions_validate(tmp_path):
    lake = tmp_path / "lake"
    landing_project(lake, "truax-creek")
    home = tmp_path / "dagster_home"
    home.mkdir()
    (home / "dagster.yaml").write_text("telemetry:\n  enabled: false\n")
    env = {**os.environ, "PROGRESS_PIPELINE_LAKE": str(lake), "DAGSTER_HOME": str(home)}
    dagster = Path(sys.executable).with_name("dagster")
    done = subprocess.run(
        [str(dagster), "definitions", "validate", "-w", "workspace.yaml"],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "All code locations passed validation" in done.stderr + done.stdout
