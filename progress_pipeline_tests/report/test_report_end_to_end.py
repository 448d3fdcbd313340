"""The reports of a real (small) run: the tiny project through ``run`` into a lake (the spr811 method), then
write_reports with the clouds the run stored. Checks what ops staff open: pictures decode at their size, the HTML is
self-contained and shows the numbers, the LAS classes match the labels, the meshes carry status colours,
and headless Chromium renders the index page with the table."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import laspy
import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest
import trimesh

from progress_pipeline.io.lake import Lake
from progress_pipeline.io.project import load_project
from progress_pipeline.orchestration.runner import LakeScans, read_transforms, read_virtual_cloud, run_in_lake
from progress_pipeline.report import element_table, write_reports
from progress_pipeline.report.clouds import CLASS_BASE
from progress_pipeline.report.labels import label_asbuilt, label_counts
from progress_pipeline.report.plots import S_CURVE_SIZE, grid_size
from progress_pipeline.report.status import STATUS_COLOURS, status_rgba
from progress_pipeline.report.views import VIEW_SIZE
from progress_pipeline_tests.builders import ELEMENTS, make_project

DATES = ["2018-07-01", "2018-07-15"]
IMAGE_DATA = re.compile(r"data:image/png;base64,[A-Za-z0-9+/=]+")


@pytest.fixture(scope="module")
def reported(tmp_path_factory):
    root = make_project(tmp_path_factory.mktemp("project") / "tiny")
    project = load_project(root)
    lake = Lake(tmp_path_factory.mktemp("lake"))
    result = run_in_lake(root, lake.root, method="spr811", report=False)  # rendered below, from the stored clouds
    virtual = read_virtual_cloud(lake, "tiny-bridge")
    scans = LakeScans(lake, "tiny-bridge", DATES)
    out = tmp_path_factory.mktemp("export")
    transforms = read_transforms(lake, "tiny-bridge", DATES)
    files = write_reports(result, project, out, virtual=virtual, scans=scans, transforms=transforms)
    return project, result, virtual, scans, out / "report", files, transforms


def test_every_file_is_written(reported):
    _, _, _, _, report, files, _ = reported
    for name in ("index.html", "heat_map.png", "difference_map.png", "s_curve.png", "s_curve.csv", "schedule_variance.csv",
                 "schedule_variance.png", "elements.csv"):  # fmt: skip
        assert (report / name).is_file(), name
    for date in DATES:
        assert files[f"report:{date}"] == report / f"{date}.html"
        for name in ("asbuilt_labelled.laz", "asbuilt_labelled.classes.json", "design_status.ply", "plan_by_element.png",
                     "oblique_by_element.png", "plan_by_distance.png", "oblique_by_distance.png", "heat_map_so_far.png"):  # fmt: skip
            assert (report / date / name).is_file(), (date, name)
    assert not list(report.rglob(".*.tmp"))  # atomic writes left no temp files


def test_pictures_decode_at_their_size(reported):
    _, _, _, _, report, _, _ = reported
    n_el, n_d = len(ELEMENTS), len(DATES)
    sizes = {"heat_map.png": grid_size(n_el, n_d), "difference_map.png": grid_size(n_el, n_d), "schedule_variance.png": grid_size(n_el, n_d),
             "s_curve.png": S_CURVE_SIZE, f"{DATES[0]}/plan_by_element.png": VIEW_SIZE, f"{DATES[1]}/oblique_by_distance.png": VIEW_SIZE,
             f"{DATES[0]}/heat_map_so_far.png": grid_size(n_el, 1)}  # fmt: skip
    for name, size in sizes.items():
        image = mpimg.imread(str(report / name))
        assert image.shape[1::-1] == size, name
        assert image[..., :3].std() > 0.05, name


def test_s_curve_and_variance_tables(reported):
    _, result, _, _, report, _, _ = reported
    s = pd.read_csv(report / "s_curve.csv")
    assert list(s.columns) == ["scan_date", "planned_pct", "actual_pct"] and s["scan_date"].tolist() == DATES
    assert np.all(np.diff(s["actual_pct"]) >= 0)  # the POC never decreases, so neither does the weighted sum
    assert np.all((s[["planned_pct", "actual_pct"]] >= 0) & (s[["planned_pct", "actual_pct"]] <= 100))
    v = pd.read_csv(report / "schedule_variance.csv")
    assert list(v.columns)[:3] == ["element", "scan_date", "variance_days"] and len(v) == len(result.poc)
    on_plan = result.poc["difference"].abs() <= 5
    assert (v.loc[on_plan.to_numpy(), "variance_days"] == 0).all()


def test_scan_reports_are_self_contained_and_show_the_numbers(reported):
    _, result, _, _, report, _, _ = reported
    for date in DATES:
        text = (report / f"{date}.html").read_text()
        assert text.count('src="data:image/png;base64,') >= 6  # four views, plan vs actual, heat map so far
        bare = IMAGE_DATA.sub("", text)
        assert not re.search(r"https?://|//cdn|<script|@import|url\(", bare, re.IGNORECASE)
        assert all(
            src.startswith("data:image/png;base64,") for src in re.findall(r'src="([^"]*)"', text)
        )  # all embedded
        for name in ELEMENTS:
            assert f">{name}<" in bare
        rmse = float(result.registration.set_index("scan_date").loc[date, "rmse_m"])
        assert f"{rmse:.3f} m" in bare
        assert 'href="index.html"' in bare and f'href="{date}/asbuilt_labelled.laz"' in bare
    index = (report / "index.html").read_text()
    assert all(f'href="{d}.html"' in index for d in DATES)
    assert not re.search(r"https?://|//cdn|<script", IMAGE_DATA.sub("", index), re.IGNORECASE)


def test_las_classes_match_the_labels(reported):
    project, _result, virtual, scans, report, _, transforms = reported
    for date in DATES:
        points = scans[date]
        labels, distance = label_asbuilt(points, virtual, transforms[date], project.config.thresholds.match)
        las = laspy.read(report / date / "asbuilt_labelled.laz")
        assert len(las.points) == len(points)
        counts = label_counts(labels, len(virtual.names))
        classification = np.asarray(las.classification)
        for i, n in enumerate(counts):
            assert int(np.sum(classification == CLASS_BASE + i)) == n
        assert int(np.sum(classification == 1)) == int(np.sum(labels < 0))
        assert np.array_equal(np.asarray(las["element_id"]), labels)
        assert np.allclose(
            np.asarray(las["distance_to_design"]), np.where(np.isfinite(distance), distance, -1), atol=1e-4
        )
        # georeferenced: the file holds the scan's coordinates, not the local ones
        assert np.allclose(np.c_[las.x, las.y, las.z][:100], points[:100] + project.scan_origin, atol=0.001)
        lookup = [v for v in las.header.vlrs if v.user_id == "LASF_Spec" and v.record_id == 0]
        assert lookup and lookup[0].lookups[CLASS_BASE + virtual.names.index("Deck")] == "Deck"  # laspy parses the VLR
        sidecar = json.loads((report / date / "asbuilt_labelled.classes.json").read_text())
        assert sidecar["classification"][str(CLASS_BASE + virtual.names.index("Deck"))] == "Deck"
        assert counts[virtual.names.index("Deck")] > 1000


def test_status_meshes_carry_status_colours(reported):
    project, result, _, _, report, _, _ = reported
    table = element_table(result.poc, project.schedule)
    for date in DATES:
        mesh = trimesh.load(report / date / "design_status.ply", process=False)
        assert len(mesh.faces) == sum(len(e.faces) for e in project.elements)
        colours = {tuple(c) for c in np.asarray(mesh.visual.face_colors)}
        day = table[table["scan_date"] == date]
        assert colours == {status_rgba(s) for s in day["status"]}
        assert set(day["status"]) <= set(STATUS_COLOURS)
        assert np.abs(mesh.vertices).max() > 1e5  # double precision, georeferenced
    day2 = table[table["scan_date"] == DATES[1]].set_index("element")["status"]
    assert day2["Deck"] == "complete" and day2["Parapet_W"] == "not-started"


def test_glb_export_loads_with_colours(reported, tmp_path):
    from progress_pipeline.report.clouds import write_status_meshes

    project, _, _, _, _, _, transforms = reported
    status = dict.fromkeys(ELEMENTS, "complete")
    path = write_status_meshes(tmp_path / "m.glb", project.elements, status, project.scan_origin, transforms[DATES[0]])
    scene = trimesh.load(path)
    assert sorted(scene.geometry) == sorted(ELEMENTS)
    for geom in scene.geometry.values():
        assert tuple(np.asarray(geom.visual.face_colors)[0]) == status_rgba("complete")


def _chromium() -> str | None:
    return shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None)


def _chromium_cmd(binary: str, profile: Path) -> list[str]:
    return [binary, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--disable-extensions", f"--user-data-dir={profile}"]  # fmt: skip


def test_index_renders_in_headless_chromium(reported, tmp_path):
    binary = _chromium()
    if binary is None:
        pytest.skip("Chromium not installed (/usr/bin/chromium): run ./setup.sh or apt-get install -y chromium")
    _, _, _, _, report, _, _ = reported
    url = (report / "index.html").resolve().as_uri()
    dom = subprocess.run(
        _chromium_cmd(binary, tmp_path / "profile") + ["--dump-dom", url], capture_output=True, text=True, timeout=120
    )
    assert dom.returncode == 0, dom.stderr[-2000:]
    table = re.search(r'<table class="summary">.*?</table>', dom.stdout, re.DOTALL)
    assert table, "the rendered index shows no POC table"
    for name in ELEMENTS:
        assert f'<td class="l">{name}</td>' in table.group(0)
    assert all(f'href="{d}.html"' in dom.stdout for d in DATES)
    shot = tmp_path / "index.png"
    run = subprocess.run(_chromium_cmd(binary, tmp_path / "profile2") + ["--window-size=1280,1600", f"--screenshot={shot}", url],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert run.returncode == 0 and shot.is_file(), run.stderr[-2000:]
    image = mpimg.imread(str(shot))
    assert image.shape[:2] == (1600, 1280)
    rgb = image[..., :3].reshape(-1, 3)
    assert rgb.std() > 0.1 and len(np.unique(np.round(rgb, 2), axis=0)) > 100  # text, table, embedded pictures


def test_reports_from_tables_alone(reported, tmp_path):
    """The lake path (``run --export`` reads the tables back, no epochs, no clouds) still gives every page."""
    from progress_pipeline.stages import ProjectResult

    project, result, _, _, _, _, _ = reported
    files = write_reports(ProjectResult(poc=result.poc, registration=result.registration), project, tmp_path)
    report = tmp_path / "report"
    assert files["index"] == report / "index.html"
    for date in DATES:
        text = (report / f"{date}.html").read_text()
        assert ">Deck<" in text and "data:image/png;base64," in text
        assert (report / date / "design_status.ply").is_file() and not (report / date / "asbuilt_labelled.laz").exists()


def test_an_unknown_poc_reads_as_unknown_everywhere(reported, tmp_path):
    """An element occluded before it was first seen has no POC (rule d): every page and table says so
    instead of printing nan or 0."""
    from progress_pipeline.stages import ProjectResult

    project, result, _, _, _, _, _ = reported
    poc = result.poc.copy()
    unknown = (poc["element"] == "Deck") & (poc["scan_date"] == DATES[0])
    poc.loc[unknown, ["poc", "poc_raw", "difference"]] = np.nan
    poc.loc[unknown, "detected"] = False
    poc["status"] = np.where(unknown, "occluded", poc.get("status", ""))
    write_reports(ProjectResult(poc=poc, registration=result.registration), project, tmp_path)
    report = tmp_path / "report"
    page = (report / f"{DATES[0]}.html").read_text()
    start = page.index(">Deck<")
    row = page[start : page.index("</tr>", start)]
    assert "occluded" in row and "nan" not in row.lower(), row
    assert "<b>\u2013</b>" in row and "<b>0</b>" not in row, row  # the POC cell: unknown, not 0
    table = pd.read_csv(report / "elements.csv")
    deck = table[(table["element"] == "Deck") & (table["scan_date"] == DATES[0])].iloc[0]
    assert pd.isna(deck["poc"]) and deck["status"] == "occluded"
    for picture in ("heat_map.png", "s_curve.png"):  # drawn, not crashed on the NaN
        assert mpimg.imread(report / picture).ndim == 3


def test_a_second_report_on_the_same_folder_redraws_nothing_and_a_new_date_only_its_own(reported, tmp_path):
    """Pictures whose inputs did not change are kept (their files untouched); a date added later draws its own
    pictures, and the pages of the other dates keep theirs."""
    from progress_pipeline.stages import ProjectResult

    project, result, _, _, _, _, _ = reported
    first = result.poc[result.poc["scan_date"] == DATES[0]]
    reg_first = result.registration[result.registration["scan_date"] == DATES[0]]
    write_reports(ProjectResult(poc=first, registration=reg_first), project, tmp_path)
    report = tmp_path / "report"
    drawn = {p: p.stat().st_mtime_ns for p in (report / DATES[0]).glob("*.png")}
    assert drawn
    write_reports(ProjectResult(poc=first, registration=reg_first), project, tmp_path)
    assert {p: p.stat().st_mtime_ns for p in drawn} == drawn  # nothing redrawn
    write_reports(result, project, tmp_path)  # the second date arrives
    assert {p: p.stat().st_mtime_ns for p in drawn} == drawn  # the first date's pictures kept
    assert (report / DATES[1] / "heat_map_so_far.png").is_file()
    assert "next scan" in (report / f"{DATES[0]}.html").read_text()  # its page links the new date


def test_a_date_after_the_last_redraws_only_its_page_and_the_link_on_the_one_before(reported, tmp_path, monkeypatch):
    """A third date after the two: the first page stays as it was (its file untouched), the second is written
    again for its new "next" link only (its pictures kept), and the new date's heat map and difference map so
    far are the project's (the whole table), copied byte for byte rather than drawn again. A value a kept page
    shows, once changed, draws that page again."""
    from progress_pipeline.report import plots
    from progress_pipeline.stages import ProjectResult

    project, result, _, _, _, _, _ = reported
    third = "2018-07-29"
    poc = pd.concat([result.poc, result.poc[result.poc["scan_date"] == DATES[1]].assign(scan_date=third)])
    reg = pd.concat(
        [result.registration, result.registration[result.registration["scan_date"] == DATES[1]].assign(scan_date=third)]
    )
    write_reports(ProjectResult(poc=result.poc, registration=result.registration), project, tmp_path)
    report = tmp_path / "report"
    first, second = report / f"{DATES[0]}.html", report / f"{DATES[1]}.html"
    before = {p: (p.stat().st_mtime_ns, p.stat().st_ino) for p in (first, second, *(report / DATES[1]).glob("*.png"))}
    drawn = []
    for name in ("heat_map_png", "difference_map_png"):
        real = getattr(plots, name)
        monkeypatch.setattr(plots, name, lambda *a, real=real, name=name, **k: drawn.append(name) or real(*a, **k))
    files = write_reports(ProjectResult(poc=poc, registration=reg), project, tmp_path)
    assert sorted(drawn) == ["difference_map_png", "heat_map_png"]  # the project's two; the new date's copied
    for name in ("heat_map", "difference_map"):
        assert (report / third / f"{name}_so_far.png").read_bytes() == files[name].read_bytes()
    assert (first.stat().st_mtime_ns, first.stat().st_ino) == before.pop(first)  # not written again
    assert (second.stat().st_mtime_ns, second.stat().st_ino) != before.pop(second)
    assert f"next scan ({third})" in second.read_text() and f"next scan ({third})" not in first.read_text()
    assert {p: (p.stat().st_mtime_ns, p.stat().st_ino) for p in before} == before  # its pictures kept
    assert IMAGE_DATA.search((report / f"{third}.html").read_text())
    reg.loc[reg["scan_date"] == DATES[0], "rmse_m"] = 0.0123
    write_reports(ProjectResult(poc=poc, registration=reg), project, tmp_path)
    assert "0.012 m" in first.read_text()  # a value it shows changed: drawn again
