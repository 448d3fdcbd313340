"""End to end: a small project folder (box elements, a noisy misaligned scan, control points) through the CLI."""

from __future__ import annotations

import numpy as np
import pytest

from progress_pipeline.io.scans import write_las
from progress_pipeline.method.transforms import apply
from progress_pipeline.tools.cli import main
from progress_pipeline_tests.builders import GEOREF, make_project, read_csv


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = make_project(tmp_path_factory.mktemp("project") / "tiny")
    out = tmp_path_factory.mktemp("export")
    assert main(["run", str(root), "--export", str(out), "--method", "spr811"]) == 0
    return root, out


def test_poc_csv_has_contract_columns_and_known_answers(exported):
    _, out = exported
    rows = read_csv(out / "poc.csv")
    assert list(rows[0])[:7] == ["element", "scan_date", "poc", "poc_raw", "planned_poc", "difference", "detected"]
    by = {(r["element"], r["scan_date"]): r for r in rows}
    assert len(rows) == 8
    assert abs(float(by["Deck", "2018-07-01"]["poc"]) - 50) <= 5  # half the deck built along its length
    assert float(by["Deck", "2018-07-15"]["poc"]) >= 95
    for abutment in ("Abutment_S", "Abutment_N"):
        assert float(by[abutment, "2018-07-01"]["poc"]) >= 95
    assert by["Parapet_W", "2018-07-15"]["detected"] == "false" and by["Parapet_W", "2018-07-15"]["poc_raw"] == ""
    assert float(by["Parapet_W", "2018-07-15"]["poc"]) == 0
    deck = by["Deck", "2018-07-01"]
    assert float(deck["difference"]) == pytest.approx(float(deck["poc"]) - float(deck["planned_poc"]))


def test_export_holds_the_report_the_run_rendered_in_the_lake(exported, tmp_path):
    """`run --export` clones the lake's report (pages, pictures, labelled LAZ clouds) instead of rendering it
    again; `--no-report` leaves it out (and the run skips the report's assets)."""
    import laspy

    _, out = exported
    report = out / "report"
    assert (report / "index.html").is_file()
    for date in ("2018-07-01", "2018-07-15"):
        assert (report / f"{date}.html").is_file()
        las = laspy.read(report / date / "asbuilt_labelled.laz")
        assert len(las.points) > 100_000 and "distance_to_design" in las.point_format.dimension_names
    root = make_project(tmp_path / "again")
    for f in (root / "scans").glob("2018-07-15*"):
        f.unlink()  # one date is enough to see the report left out
    bare = tmp_path / "bare"
    assert main(["run", str(root), "--export", str(bare), "--no-report", "--lake", str(tmp_path / "lake")]) == 0
    assert (bare / "poc.csv").is_file() and not (bare / "report").exists()
    assert not list((tmp_path / "lake" / "assets").rglob("labelled_cloud"))


def test_registration_csv_reports_matches_and_rmse(exported):
    _, out = exported
    rows = read_csv(out / "registration.csv")
    assert [r["scan_date"] for r in rows] == ["2018-07-01", "2018-07-15"]
    assert list(rows[0])[:4] == ["scan_date", "points_in", "points_matched", "rmse_m"]
    for r in rows:
        assert int(r["points_matched"]) > 0.5 * int(r["points_near_design"]) > 0
        assert int(r["points_in"]) > 150_000  # every point of both passes was read (before cropping)
        assert float(r["rmse_m"]) < 0.05


def test_schedule_naming_unknown_element_fails_with_one_line(tmp_path, capsys):
    root = make_project(tmp_path / "bad", extra_schedule_row="Pier_9,2018-07-01,10\n")
    assert main(["run", str(root)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "schedule.csv" in err and "Pier_9" in err


def test_scan_far_from_design_fails_without_a_table(tmp_path, capsys):
    root = make_project(tmp_path / "far")
    for f in (root / "scans").iterdir():
        f.unlink()
    write_las(
        root / "scans" / "2018-07-01.las",
        np.random.default_rng(0).uniform(0, 10, (5000, 3)),
        GEOREF[:3, 3] + [9000.0, 0, 0],
    )
    out = tmp_path / "out"
    assert main(["run", str(root), "--export", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "2018-07-01.las" in err and len(err.splitlines()) == 1
    assert not (out / "poc.csv").exists()


@pytest.mark.parametrize("method", ["spr811", "coverage"])
def test_scan_with_nothing_built_fails_registration_loudly(tmp_path, capsys, method):
    """Only bare ground near the design (nothing within 7 cm of any design face): the date fails, no table."""
    root = make_project(tmp_path / "bare")
    for f in (root / "scans").iterdir():
        f.unlink()
    rng = np.random.default_rng(2)
    ground = np.column_stack([rng.uniform(-5, 25, 40000), rng.uniform(-5, 15, 40000), np.full(40000, -0.6)])
    write_las(root / "scans" / "2018-07-01.las", apply(GEOREF, ground) - GEOREF[:3, 3], GEOREF[:3, 3])
    out = tmp_path / "out"
    assert main(["run", str(root), "--export", str(out), "--method", method, "--lake", str(tmp_path / "lake")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "2018-07-01" in err, err
    assert not (out / "poc.csv").exists()


def test_a_rerun_keeps_what_is_unchanged_and_computes_a_new_date(tmp_path):
    """`run` again on the same lake computes nothing it already has (same files, same code); a scan date added
    to the folder is the only date computed; `--recompute` computes every date again."""
    import shutil

    from progress_pipeline.io.lake import Lake

    root = make_project(tmp_path / "tiny")
    later = tmp_path / "later"
    later.mkdir()
    for f in sorted((root / "scans").glob("2018-07-15*")):
        shutil.move(f, later / f.name)  # the second date arrives later
    lake = Lake(tmp_path / "lake")

    def runs():
        rows = lake.read_lineage()
        return rows[rows["asset"] == "raw_poc"]["partition"].tolist()

    assert main(["run", str(root), "--lake", str(lake.root), "--no-report"]) == 0
    assert runs() == ["2018-07-01"]
    assert main(["run", str(root), "--lake", str(lake.root), "--no-report"]) == 0
    assert runs() == ["2018-07-01"]  # nothing computed again
    for f in later.iterdir():
        shutil.copy(f, root / "scans" / f.name)
    assert main(["run", str(root), "--lake", str(lake.root), "--no-report"]) == 0
    assert runs() == ["2018-07-01", "2018-07-15"]  # only the new date
    assert main(["run", str(root), "--lake", str(lake.root), "--no-report", "--recompute"]) == 0
    assert sorted(runs()) == ["2018-07-01", "2018-07-01", "2018-07-15", "2018-07-15"]


def test_a_rerun_keeps_the_roll_ups_until_a_file_they_read_or_wrote_changes(tmp_path, capsys):
    """With nothing new, `run` again writes no roll-up (the POC and registration tables, the report, the owners'
    files: their inputs are the same files for the same dates); a report file deleted from the lake, or a new
    scan date, makes them run again, and the deleted file is back."""
    import shutil

    from progress_pipeline.io.lake import Lake

    root = make_project(tmp_path / "tiny")
    later = tmp_path / "later"
    later.mkdir()
    for f in sorted((root / "scans").glob("2018-07-15*")):
        shutil.move(f, later / f.name)
    lake = Lake(tmp_path / "lake")

    def written(asset: str) -> int:
        rows = lake.read_lineage()
        return int((rows["asset"] == asset).sum())

    rollups = ("poc_table", "registration_table", "progress_report", "owner_exports")
    assert main(["run", str(root), "--lake", str(lake.root)]) == 0
    assert [written(a) for a in rollups] == [1, 1, 1, 1]
    first = capsys.readouterr().out
    assert main(["run", str(root), "--lake", str(lake.root)]) == 0
    assert [written(a) for a in rollups] == [1, 1, 1, 1]  # kept
    assert capsys.readouterr().out == first  # the same tables, read from the lake
    pages = sorted(lake.root.glob("reports/*/report/index.html"))
    assert len(pages) == 1
    pages[0].unlink()
    assert main(["run", str(root), "--lake", str(lake.root)]) == 0
    assert written("progress_report") == 2 and pages[0].is_file()
    for f in later.iterdir():
        shutil.copy(f, root / "scans" / f.name)
    assert main(["run", str(root), "--lake", str(lake.root)]) == 0
    assert [written(a) for a in rollups] == [3, 3, 3, 3]


def test_the_command_leaves_its_objects_frozen_for_the_interpreters_exit():
    """The interpreter's exit collects every tracked object (~0.4 M after a run, ~1 s); ``main`` freezes them
    at exit first, so the last collections skip them. Checked from an exit handler that runs after main's."""
    import subprocess
    import sys

    code = (
        "import atexit, gc\n"
        "atexit.register(lambda: print('frozen at exit:', gc.get_freeze_count()))\n"
        "from progress_pipeline.tools.cli import main\n"
        "main(['verify', '--help'])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120).stdout
    frozen = int(out.strip().splitlines()[-1].split(":")[1])
    assert frozen > 10_000  # the imported modules' objects and more, not a handful
