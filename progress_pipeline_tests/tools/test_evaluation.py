"""Scoring against the simulator's ground truth, and the demo command on one date."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

from progress_pipeline.io.project import load_project
from progress_pipeline.simulate import generate_demo_project
from progress_pipeline.tools.cli import main
from progress_pipeline.tools.evaluation import (
    compare,
    ensure_family_project,
    registration_errors,
    summary,
    true_transforms,
)


def test_summary_counts_errors_and_detection():
    poc = pd.DataFrame({"element": ["A", "B", "C", "D"], "scan_date": ["d"] * 4, "poc": [50.0, 0.0, 100.0, 12.0]})
    truth = pd.DataFrame(
        {"element": ["A", "B", "C", "D"], "scan_date": ["d"] * 4, "true_poc": [44.0, 30.0, 100.0, 0.0]}
    )
    s = summary(compare(poc, truth))
    assert s["mean_abs_error"] == round((6 + 30 + 0 + 12) / 4, 2) and s["max_abs_error"] == 30
    assert s["cells_over_5"] == 3 and s["cells_over_10"] == 2
    assert s["detection_precision"] == round(2 / 3, 3) and s["detection_recall"] == round(2 / 3, 3)


def test_summary_keeps_unknown_cells_apart():
    poc = pd.DataFrame({"element": ["A", "B"], "scan_date": ["d"] * 2, "poc": [np.nan, 40.0]})
    truth = pd.DataFrame({"element": ["A", "B"], "scan_date": ["d"] * 2, "true_poc": [100.0, 44.0]})
    s = summary(compare(poc, truth))
    assert s["cells_unknown"] == 1 and s["mean_abs_error"] == 4.0 and s["max_abs_error"] == 4.0
    assert s["mean_abs_error_unknown_as_0"] == (100 + 4) / 2
    assert s["detection_recall"] == 0.5  # an unknown cell is not a detection


def test_true_transform_scores_zero_and_a_shift_scores_its_size(tmp_path):
    folder = generate_demo_project(tmp_path / "demo", preset="test", dates=["2018-07-24"], points_per_epoch=20_000)
    project = load_project(folder)
    true = true_transforms(project)["2018-07-24"]
    shifted = true.copy()
    shifted[:3, 3] += [0.03, 0.0, 0.04]
    reg = pd.DataFrame(
        {
            "scan_date": ["2018-07-24"] * 2,
            "transform": [" ".join(f"{v:.12g}" for v in m.ravel()) for m in (true, shifted)],
        }
    )
    errors = registration_errors(project, reg)["registration_error_m"].to_numpy()
    assert errors[0] < 1e-6 and abs(errors[1] - 0.05) < 1e-5


def test_demo_command_prints_tables_beside_truth(tmp_path, capsys):
    assert main(["demo", "--lake", str(tmp_path / "lake"), "--dates", "2018-08-22"]) == 0
    out = capsys.readouterr().out
    assert "As-built POC" in out and "Ground truth" in out and "against truth: mean |error|" in out
    mean = float(out.split("mean |error| ")[1].split(" ")[0])
    assert mean <= 3.0  # one late date: everything but Parapet_W complete, and that one 60 % along its length


def test_family_tables_score_each_method_and_category():
    from progress_pipeline.tools.evaluation import family_tables

    cells = pd.DataFrame(
        {
            "seed": [1] * 6,
            "method": ["coverage"] * 3 + ["spr811"] * 3,
            "element": ["A", "B", "C"] * 2,
            "poc": [100.0, np.nan, 30.0, 88.0, 12.0, 50.0],
            "true_poc": [100.0, 0.0, 50.0] * 2,
            "category": ["complete", "not-started", "partial-lifts"] * 2,
            "kind": ["deck", "parapet", "pier"] * 2,
            "direction": ["along", "along", "lifts"] * 2,
            "scan_date": ["2020-01-01"] * 6,
            "screened_share": [0.0, 0.1, 0.2] * 2,
            "top_share": [1.0, 0.2, 0.0] * 2,
        }
    )
    cells["error"] = cells["poc"] - cells["true_poc"]
    bridges = pd.DataFrame({"seed": [1, 1], "method": ["coverage", "spr811"], "cells": [3, 3]})
    tables = family_tables(cells, bridges)
    agg = tables["aggregate"].set_index("method")
    assert agg.loc["coverage", "mean_abs_error"] == 10.0 and agg.loc["coverage", "unknown"] == 1
    assert agg.loc["spr811", "cells_over_10"] == 2 and agg.loc["spr811", "max_abs_error"] == 12.0
    cat = tables["categories"].set_index(["category", "method"])
    assert cat.loc[("not-started", "coverage"), "unknown_pct"] == 100.0
    assert cat.loc[("partial-lifts", "coverage"), "mean_abs_error"] == 20.0
    pat = tables["patterns"].set_index(["pattern", "method"])
    assert (
        pat.loc[("pier-in-lifts", "spr811"), "cells"] == 1
        and pat.loc[("parapet-not-started", "coverage"), "unknown"] == 1
    )


def test_evaluate_set_generates_once_and_scores_a_family_bridge(tmp_path, capsys):
    args = ["evaluate", "--set", "dev", "--seeds", "101", "--methods", "spr811", "--points", "20000"]
    assert main([*args, "--work", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "### Set `dev`" in out and re.search(r"\| spr811 +\|", out) and "Per category" in out
    cells = pd.read_csv(tmp_path / "family-dev-cells.csv")
    truth = pd.read_csv(next(tmp_path.glob("family-101-v*-p20000")) / "truth" / "truth.csv")
    assert len(cells) == len(truth) and set(cells["category"]) <= set(truth["category"])
    assert (tmp_path / "family-dev.md").read_text().startswith("### Set `dev`")
    scenario = next(tmp_path.glob("family-101-v*-p20000")) / "truth" / "scenario.json"
    stamp = scenario.stat().st_mtime_ns
    folder, seconds = ensure_family_project(tmp_path, 101, points_per_epoch=20_000)  # cached: not generated again
    assert folder == scenario.parent.parent and seconds == 0.0 and scenario.stat().st_mtime_ns == stamp
