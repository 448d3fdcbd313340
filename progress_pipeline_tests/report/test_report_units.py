"""Report pieces on hand-made tables: picture sizes, difference bands, S-curve, schedule variance, status,
progress bars, Dagster metadata, HTML self-containment. No pipeline run (fast)."""

from __future__ import annotations

import datetime as dt
import re
import subprocess
import sys

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest

from progress_pipeline.method.neighbours import Tree
from progress_pipeline.model import ElementMesh, VirtualCloud
from progress_pipeline.report import html, plots, views
from progress_pipeline.report.labels import label_asbuilt, label_counts
from progress_pipeline.report.status import derive_status, element_status
from progress_pipeline.tools.progress import DateProgress, progress
from progress_pipeline_tests.builders import box_mesh

ELEMENTS = ["Abutment_N", "Deck", "Parapet_W"]
DATES = ["2018-07-01", "2018-07-08", "2018-07-15"]


def poc_table() -> pd.DataFrame:
    poc = {"Abutment_N": [50, 100, 100], "Deck": [0, 40, 90], "Parapet_W": [0, 0, 0]}
    planned = {"Abutment_N": [40, 100, 100], "Deck": [0, 52, 100], "Parapet_W": [0, 0, np.nan]}
    rows = []
    for e in ELEMENTS:
        for i, d in enumerate(DATES):
            rows.append(
                {
                    "element": e,
                    "scan_date": d,
                    "poc": float(poc[e][i]),
                    "poc_raw": float(poc[e][i]) if poc[e][i] else np.nan,
                    "planned_poc": planned[e][i],
                    "difference": poc[e][i] - planned[e][i],
                    "detected": poc[e][i] > 0,
                    "status": "",
                }
            )
    return pd.DataFrame(rows)


def decoded(path) -> np.ndarray:
    return mpimg.imread(str(path))


def test_grid_pictures_decode_at_their_documented_size(tmp_path):
    poc = poc_table()
    expected = plots.grid_size(len(ELEMENTS), len(DATES))
    for fn, name in ((plots.heat_map_png, "heat.png"), (plots.difference_map_png, "diff.png")):
        image = decoded(fn(poc, tmp_path / name))
        assert image.shape[1::-1] == expected  # (width, height)
        assert image[..., :3].std() > 0.05  # not blank
    assert plots.grid_size(12, 9) == (1210, 669)  # the report's table: 12 elements x 9 dates
    bars = decoded(plots.plan_vs_actual_png(poc, DATES[1], tmp_path / "bars.png"))
    assert bars.shape[1::-1] == plots.bars_size(len(ELEMENTS))


def test_difference_bands_follow_the_evaluation_bins():
    assert [plots.difference_band(v) for v in (0, 5, -5, 5.5, -10, 10.5, -30, np.nan)] == [
        "close", "close", "close", "check", "check", "unacceptable", "unacceptable", "none"
    ]  # fmt: skip


def test_pictures_are_deterministic(tmp_path):
    poc = poc_table()
    a = plots.heat_map_png(poc, tmp_path / "a.png").read_bytes()
    b = plots.heat_map_png(poc, tmp_path / "b.png").read_bytes()
    assert a == b


def test_s_curve_weights_by_area_and_table():
    elements = [
        ElementMesh(n, *box_mesh((0, 0, 0), size)) for n, size in zip(ELEMENTS, [(1, 1, 1), (2, 1, 1), (1, 1, 2)])
    ]
    weights = plots.element_weights(elements)
    assert weights == pytest.approx({"Abutment_N": 6.0, "Deck": 10.0, "Parapet_W": 10.0})
    volumes = plots.element_weights(elements, by="volume")
    assert volumes == pytest.approx({"Abutment_N": 1.0, "Deck": 2.0, "Parapet_W": 2.0})
    table = plots.s_curve_table(poc_table(), weights)
    assert list(table.columns) == ["scan_date", "planned_pct", "actual_pct"]
    assert table["actual_pct"].tolist() == pytest.approx(
        [(6 * 50) / 26, (6 * 100 + 10 * 40) / 26, (6 * 100 + 10 * 90) / 26]
    )
    assert table["planned_pct"].iloc[2] == pytest.approx((6 * 100 + 10 * 100) / 26)  # missing plan counts as 0
    assert np.all(np.diff(table["actual_pct"]) >= 0)
    with pytest.raises(ValueError, match="Parapet_W"):
        plots.s_curve_table(poc_table(), {"Abutment_N": 1.0, "Deck": 1.0})


def test_s_curve_png_size(tmp_path):
    schedule = pd.DataFrame(
        {
            "element": ELEMENTS * 2,
            "date": [dt.date(2018, 7, 1)] * 3 + [dt.date(2018, 7, 15)] * 3,
            "planned_poc": [40.0, 0.0, 0.0, 100.0, 100.0, 0.0],
        }
    )
    weights = dict.fromkeys(ELEMENTS, 1.0)
    image = decoded(plots.s_curve_png(poc_table(), weights, tmp_path / "s.png", schedule=schedule))
    assert image.shape[1::-1] == plots.S_CURVE_SIZE
    planned = plots.planned_overall(
        schedule, weights, np.array([dt.date(2018, 7, d).toordinal() for d in (1, 8, 15)], float)
    )
    assert planned == pytest.approx([40 / 3, 120 / 3, 200 / 3])


def test_schedule_variance_hand_worked_example():
    # plan 0 % on 07-01 -> 100 % on 07-11 (10 % a day); as-built 50 % on 07-01 is where the plan is on 07-06
    schedule = pd.DataFrame(
        {"element": ["E", "E"], "date": [dt.date(2018, 7, 1), dt.date(2018, 7, 11)], "planned_poc": [0.0, 100.0]}
    )
    poc = pd.DataFrame(
        {
            "element": "E",
            "scan_date": ["2018-07-01", "2018-07-06", "2018-07-06", "2018-07-06", "2018-06-20", "2018-07-20"],
            "poc": [50.0, 20.0, 100.0, 53.0, 0.0, 100.0],
            "planned_poc": [0.0, 50.0, 50.0, 50.0, np.nan, 100.0],
        }
    )
    v = plots.schedule_variance(poc, schedule)
    assert list(v.columns)[:3] == ["element", "scan_date", "variance_days"]
    assert v["variance_days"].tolist() == [5.0, -3.0, 5.0, 0.0, 0.0, 0.0]
    assert v["note"].iloc[3].startswith("within")  # 53 vs 50: close enough counts as on schedule
    assert plots.schedule_variance(poc, schedule, tolerance=0)["variance_days"].iloc[3] == pytest.approx(0.3)


def test_schedule_variance_edge_cases():
    schedule = pd.DataFrame(
        {
            "element": ["A", "A", "B", "B"],
            "date": [dt.date(2018, 7, 1), dt.date(2018, 7, 11)] * 2,
            "planned_poc": [30.0, 90.0, 30.0, 30.0],
        }
    )
    poc = pd.DataFrame(
        {
            "element": ["A", "A", "B", "C"],
            "scan_date": ["2018-07-20", "2018-07-01", "2018-07-05", "2018-07-05"],
            "poc": [100.0, 0.0, 36.0, 10.0],
            "planned_poc": [90.0, 30.0, 30.0, np.nan],
        }
    )
    v = plots.schedule_variance(poc, schedule).set_index(["element", "scan_date"])
    assert (
        np.isnan(v.loc[("A", "2018-07-20"), "variance_days"])
        and v.loc[("A", "2018-07-20"), "note"] == "beyond the plan"
    )
    assert (
        np.isnan(v.loc[("A", "2018-07-01"), "variance_days"])
        and v.loc[("A", "2018-07-01"), "note"] == "behind since the plan starts"
    )
    assert np.isnan(v.loc[("B", "2018-07-05"), "variance_days"])  # a flat plan never reaches 36 %
    assert v.loc[("C", "2018-07-05"), "note"] == "no schedule"


def test_status_is_the_methods_or_derived():
    assert derive_status(0, False) == "not-started"
    assert derive_status(100, False) == "complete"
    assert derive_status(40, False) == "occluded"
    assert derive_status(40, True) == "in-progress"
    assert derive_status(96, True) == "complete"
    df = pd.DataFrame({"poc": [40.0, 40.0], "detected": [True, True], "status": ["", "occluded"]})
    assert element_status(df).tolist() == ["in-progress", "occluded"]


def test_label_asbuilt_nearest_element_within_threshold():
    virtual = VirtualCloud(
        points=np.array([[0.0, 0, 0], [10.0, 0, 0]]), labels=np.array([0, 1], np.int32), names=("A", "B")
    )
    shift = np.eye(4)
    shift[:3, 3] = [1.0, 0, 0]  # design -> scan: one metre east
    scan = np.array([[1.02, 0, 0], [11.0, 0.05, 0], [5.0, 0, 0], [11.0, 0, 0.2]])
    labels, distance = label_asbuilt(scan, virtual, shift, 0.07)
    assert labels.dtype == np.int32 and labels.tolist() == [0, 1, -1, -1]
    assert distance[[0, 1, 3]] == pytest.approx([0.02, 0.05, 0.2])
    assert distance[2] == np.inf  # 4 m off: beyond the 1 m the distance is measured to
    assert label_counts(labels, 2).tolist() == [1, 1]


def test_label_asbuilt_is_one_nearest_query_out_to_its_reach():
    """Labels and distances equal a single KD-tree query bounded at the reach (1 m), the point at exactly
    the threshold included, though the points within the threshold are answered by a tighter query first."""
    rng = np.random.default_rng(4)
    virtual = VirtualCloud(
        points=np.vstack([rng.uniform([0, 0, 0], [10, 4, 0], (5000, 3)), [[20.0, 0, 0]]]),
        labels=np.r_[np.zeros(2500, np.int32), np.ones(2501, np.int32)],
        names=("A", "B"),
    )
    threshold = 0.0625  # a power of two: a point at exactly this distance is exactly this far
    scan = np.vstack([rng.uniform([-1, -1, -1.5], [11, 5, 1.5], (20000, 3)), [[20.0, 0, threshold]]])
    labels, distance = label_asbuilt(scan, virtual, np.eye(4), threshold)
    d, i = Tree(virtual.points).query(scan, k=1, distance_upper_bound=1.0)
    near = d <= threshold
    assert np.array_equal(distance, d)
    assert np.array_equal(labels, np.where(near, virtual.labels[np.minimum(i, len(virtual.labels) - 1)], -1))
    assert labels[-1] == 1 and distance[-1] == threshold
    assert 0 < near.sum() < len(scan) and np.isinf(distance).any() and (np.isfinite(distance) & ~near).any()


def test_views_have_fixed_size_and_colour(tmp_path):
    rng = np.random.default_rng(1)
    points = np.vstack(
        [rng.uniform([0, 0, 0], [20, 10, 0.1], (20000, 3)), rng.uniform([0, 0, -3], [30, 15, -2.9], (20000, 3))]
    )
    labels = np.r_[np.zeros(10000, np.int32), np.ones(10000, np.int32), np.full(20000, -1, np.int32)]
    distance = np.r_[rng.uniform(0, 0.1, 20000), np.full(20000, 3.0)]
    for fn in (views.plan_view_png, views.oblique_view_png):
        for colour in ("element", "distance"):
            image = decoded(
                fn(
                    points,
                    labels,
                    ["Deck", "Parapet"],
                    tmp_path / f"{fn.__name__}_{colour}.png",
                    distance=distance,
                    color_by=colour,
                )
            )
            assert image.shape[1::-1] == views.VIEW_SIZE
            rgb = image[..., :3].reshape(-1, 3)
            assert len(np.unique(np.round(rgb, 2), axis=0)) > 20  # coloured points, not an empty frame
    picked = views.subsample(10, 5)
    assert len(picked) == 5 and len(set(picked)) == 5 and np.all(np.diff(picked) > 0) and picked.max() < 10
    assert views.subsample(3, 5).tolist() == [0, 1, 2]


def test_raster_sources_show_the_nearest_point_of_each_pixel_and_fill_one_gap():
    """Pixels of 1 m over a 4 x 3 m frame: two points in one pixel (the nearer, index 1, wins), one far point
    alone; a pixel between two near points (> 0.15 m nearer than nothing) takes the nearer neighbour's."""
    u = np.array([0.5, 0.5, 3.5, 0.5, 2.5])
    v = np.array([0.5, 0.5, 2.5, 2.5, 0.5])
    depth = np.array([5.0, 1.0, 9.0, 2.0, 3.0])
    source, zbuf, extent = views.raster_sources(u, v, depth, (4, 3), (0.0, 4.0, 0.0, 3.0), splat=0)
    assert extent == (0.0, 4.0, 0.0, 3.0)
    assert source.tolist() == [[3, -1, -1, 2], [-1, -1, -1, -1], [1, -1, 4, -1]]  # row 0 at the top
    assert zbuf[2, 0] == 1.0 and np.isinf(zbuf[1, 1])
    filled, _, _ = views.raster_sources(u, v, depth, (4, 3), (0.0, 4.0, 0.0, 3.0), splat=1)
    assert filled[2, 1] == 1 and filled[1, 0] == 1  # empty, with >= 2 nearer neighbours: the nearest's point
    assert filled[0, 2] == -1  # one neighbour only (the far corner point): stays empty
    rgb = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    image, _, _ = views.rasterise(u, v, depth, rgb, (4, 3), (0.0, 4.0, 0.0, 3.0), splat=1)
    assert np.array_equal(image, views.paint(filled, rgb))
    assert image[2, 1].tolist() == [0.4, 0.5, 0.6] and image[0, 1].tolist() == [1.0, 1.0, 1.0]


def test_each_view_is_rasterised_once_for_both_colourings(tmp_path, monkeypatch):
    """``plan_views`` / ``oblique_views`` draw both colourings from one raster, byte for byte the pictures
    ``plan_view_png`` / ``oblique_view_png`` draw one colouring at a time."""
    rng = np.random.default_rng(2)
    points = rng.uniform([0, 0, 0], [20, 10, 3], (30000, 3))
    labels = np.where(points[:, 2] > 0.5, (points[:, 0] // 10).astype(np.int64), -1)
    distance = np.abs(points[:, 2] - 2.0) / 10
    names = ["Deck", "Parapet"]
    calls = []
    real = views.raster_sources

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(views, "raster_sources", counted)
    for one, both in ((views.plan_view_png, views.plan_views), (views.oblique_view_png, views.oblique_views)):
        alone = {
            c: one(points, labels, names, tmp_path / f"{one.__name__}_{c}.png", distance=distance, color_by=c)
            for c in ("element", "distance")
        }
        del calls[:]
        paths = {c: tmp_path / f"{both.__name__}_{c}.png" for c in ("element", "distance")}
        drawn = both(points, labels, names, paths, distance)
        assert len(calls) == 1
        for c in ("element", "distance"):
            assert drawn[c].read_bytes() == alone[c].read_bytes()


def test_html_is_self_contained(tmp_path):
    poc = poc_table().assign(status=lambda d: element_status(d))
    png = plots.heat_map_png(poc, tmp_path / "heat.png")
    registration = {
        "scan_date": DATES[0],
        "points_in": 123456,
        "points_matched": 4567,
        "rmse_m": 0.0234,
        "transform": " ".join(["1", "0", "0", "0"] * 4),
    }
    page = html.write_scan_report(
        tmp_path / "r.html", DATES[0], registration, poc[poc.scan_date == DATES[0]], {"heat map": png}, "tiny <bridge>"
    )
    text = page.read_text()
    assert "data:image/png;base64," in text and "0.023 m" in text and "tiny &lt;bridge&gt;" in text
    for name in ELEMENTS:
        assert name in text
    without_images = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", text)
    assert not re.search(r"https?://|//cdn|<script|@import|url\(", without_images, re.IGNORECASE)


def test_progress_is_quiet_off_terminal(capsys):
    assert list(progress(range(3), "dates")) == [0, 1, 2]
    with DateProgress(2) as bar:
        bar("2018-07-01")
        bar.stage("register")
        bar("2018-07-15")
    assert capsys.readouterr().err == ""


def test_dagster_metadata_leads_with_the_pictures_then_the_grid(tmp_path):
    from progress_pipeline.orchestration.metadata import (
        POC_COLUMNS,
        dagster_metadata,
        registration_metadata,
        table_metadata,
    )

    poc = poc_table()
    heat = plots.heat_map_png(poc, tmp_path / "h.png")
    diff = plots.difference_map_png(poc, tmp_path / "d.png")
    meta = dagster_metadata(poc, heat, diff, heat)
    assert list(meta)[:4] == ["heat_map", "difference_map", "s_curve", "poc_by_date"]
    assert meta["difference_map"].value.startswith("![as-built - planned")
    header = [cell.strip() for cell in meta["poc_by_date"].value.splitlines()[0].strip("|").split("|")]
    assert header == ["element", "07-01", "07-08", "07-15"]  # the compact grid: one column per date
    table = table_metadata(poc, POC_COLUMNS)
    assert type(table).__name__ == "TableMetadataValue"
    assert len(table.records) == len(poc)
    assert [c.name for c in table.schema.columns][:7] == [
        "element",
        "scan_date",
        "poc",
        "poc_raw",
        "planned_poc",
        "difference",
        "detected",
    ]
    assert table.records[0].data["poc_raw"] == 50.0 and table.records[1].data["poc_raw"] == 100.0
    assert meta["heat_map"].value.startswith("![POC heat map](data:image/png;base64,")
    import dagster as dg

    dg.MaterializeResult(
        metadata={**meta, "t": table, **registration_metadata({"rmse_m": 0.02})}
    )  # dagster accepts the values
    reg = registration_metadata(
        {
            "rmse_m": 0.021,
            "points_in": 10,
            "points_matched": 5,
            "icp_converged": True,
            "transform": " ".join(["0"] * 16),
        }
    )
    assert reg["rmse_m"].value == 0.021 and reg["points_matched"].value == 5 and "transform" in reg


def test_report_package_does_not_import_dagster_or_pyplot():
    code = "import sys, progress_pipeline.report; print('dagster' in sys.modules, 'matplotlib.pyplot' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"]


def test_classification_mapping_fits_las():
    from progress_pipeline.report.clouds import class_table, element_classes

    assert element_classes(np.array([-1, 0, 1, 191, 250])).tolist() == [1, 64, 65, 255, 255]
    assert class_table(["A", "B"]) == {1: "not on an element", 64: "A", 65: "B"}


def test_a_report_copies_the_headline_pictures_only_when_drawn_from_its_own_inputs(tmp_path):
    """``write_project_pictures(..., drawn=folder)`` takes a picture from a ``draw_headline_pictures`` folder
    only when that folder drew it from the same table and weights: the bytes are then those drawing gives; a
    picture drawn from another table, or deleted, is drawn anew (never a stale copy)."""
    from progress_pipeline.config import ProjectConfig
    from progress_pipeline.report import ReportProject, draw_headline_pictures, element_table, write_project_pictures

    elements = tuple(ElementMesh(n, *box_mesh((3.0 * i, 0, 0), (1, 1, 1 + i))) for i, n in enumerate(ELEMENTS))
    project = ReportProject(ProjectConfig(name="p"), elements, None, np.zeros(3), np.zeros(3))
    table = element_table(poc_table(), None)
    fresh = write_project_pictures(table, project, tmp_path / "fresh")  # nothing to copy: all drawn
    ui = draw_headline_pictures(table, elements, None, tmp_path / "ui")
    for name in ("heat_map", "difference_map", "s_curve"):
        assert ui[name].read_bytes() == fresh[name].read_bytes()
    other = poc_table().assign(poc=lambda t: t["poc"].where(t["element"] != "Deck", 100.0))
    draw_headline_pictures(element_table(other, None), elements, None, tmp_path / "other")
    (tmp_path / "ui" / "s_curve.png").unlink()
    for name in ("heat_map", "difference_map", "s_curve"):  # a copy would show up as these marked bytes
        for folder in ("ui", "other"):
            if (tmp_path / folder / f"{name}.png").is_file():
                (tmp_path / folder / f"{name}.png").write_bytes(b"copied " + name.encode())
    copied = write_project_pictures(table, project, tmp_path / "copied", drawn=tmp_path / "ui")
    assert copied["heat_map"].read_bytes() == b"copied heat_map"  # same inputs: taken as drawn there
    assert copied["difference_map"].read_bytes() == b"copied difference_map"
    assert copied["s_curve"].read_bytes() == fresh["s_curve"].read_bytes()  # gone there: drawn
    redrawn = write_project_pictures(table, project, tmp_path / "redrawn", drawn=tmp_path / "other")
    for name in ("heat_map", "difference_map", "s_curve"):  # another table's pictures: all drawn
        assert redrawn[name].read_bytes() == fresh[name].read_bytes()
