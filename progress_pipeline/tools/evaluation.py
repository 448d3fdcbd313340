"""Accuracy against the simulator's ground truth: the demo command and the method comparison.

Ground truth lives in a demo project's ``truth/`` folder, which the pipeline itself never reads; only this
module does, after the fact, to score a result.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import PipelineError
from ..io.project import load_project
from ..method.transforms import parse_matrix, pose_gap
from ..model import Project


def read_truth(project_dir: Path) -> pd.DataFrame:
    truth = pd.read_csv(Path(project_dir) / "truth" / "truth.csv", dtype={"date": str})
    return truth.rename(columns={"date": "scan_date"})[["element", "scan_date", "true_poc"]]


def true_transforms(project: Project) -> dict[str, np.ndarray]:
    """Per date, the simulator's exact design -> scan transform in the pipeline's local frames."""
    drift = pd.read_csv(project.root / "truth" / "drift.csv", dtype={"date": str})
    to_world = np.eye(4)
    to_world[:3, 3] = project.design_origin
    out = {}
    for _, row in drift.iterrows():
        scan = np.array([[row[f"scan_{i}{j}"] for j in range(4)] for i in range(4)], dtype=float)
        scan[:3, 3] -= project.scan_origin
        out[row["date"]] = scan @ to_world
    return out


def registration_errors(project: Project, registration: pd.DataFrame) -> pd.DataFrame:
    """Per date: how far the design lands from where the simulator put it (max over design vertices)."""
    truth = true_transforms(project)
    vertices = np.vstack([e.vertices for e in project.elements])
    rows = []
    for _, r in registration.iterrows():
        moved, degrees = pose_gap(truth[r["scan_date"]], parse_matrix(r["transform"]), vertices)
        rows.append({"scan_date": r["scan_date"], "registration_error_m": moved, "rotation_error_deg": degrees})
    return pd.DataFrame(rows)


def compare(poc: pd.DataFrame, truth: pd.DataFrame) -> pd.DataFrame:
    out = poc.merge(truth, on=["element", "scan_date"], how="left")
    out["error"] = out["poc"] - out["true_poc"]
    return out


def summary(compared: pd.DataFrame, registration_error: pd.DataFrame | None = None) -> dict:
    """Errors over the cells that have a value; cells the method leaves unknown (occluded before it was first
    seen, rule d; in forms, rule e) are counted apart, and what they would cost read as 0 % is reported beside."""
    err = compared["error"].abs()
    unknown = compared["poc"].isna()
    built = compared["true_poc"] > 0
    said_built = compared["poc"] > 0
    tp = int((built & said_built).sum())
    out = {
        "cells": int(len(compared)),
        "cells_unknown": int(unknown.sum()),
        "mean_abs_error": round(float(err.mean()), 2) if (~unknown).any() else float("nan"),
        "mean_abs_error_unknown_as_0": round(float(err.where(~unknown, compared["true_poc"].abs()).mean()), 2),
        "max_abs_error": round(float(err.max()), 1),
        "cells_over_5": int((err > 5).sum()),
        "cells_over_10": int((err > 10).sum()),
        "detection_precision": round(tp / max(int(said_built.sum()), 1), 3),
        "detection_recall": round(tp / max(int(built.sum()), 1), 3),
    }
    if registration_error is not None and len(registration_error):
        out["registration_error_max_m"] = round(float(registration_error["registration_error_m"].max()), 4)
        out["registration_error_mean_m"] = round(float(registration_error["registration_error_m"].mean()), 4)
    return out


def score_project(project_dir: Path, result, project: Project | None = None) -> tuple[pd.DataFrame, dict]:
    project = project if project is not None else load_project(project_dir)
    compared = compare(result.poc, read_truth(project_dir))
    reg = registration_errors(project, result.registration)
    return compared, summary(compared, reg)


def print_demo(result, project_dir: Path, out) -> dict:
    """The as-built table beside ground truth and the plan, with the errors against truth."""
    from ..report.plots import element_by_date
    from ..report.text import format_table
    from .cli import print_result

    compared, stats = score_project(project_dir, result)
    print_result(result, out=out)
    print(file=out)
    print(format_table(element_by_date(compared, "true_poc"), "Ground truth (simulator, %)"), file=out)
    print(file=out)
    print(format_table(element_by_date(compared, "error"), "As-built - truth (%)", signed=True), file=out)
    print(file=out)
    print(
        f"against truth: mean |error| {stats['mean_abs_error']:.1f} points, max {stats['max_abs_error']:.0f}, "
        f"{stats['cells_over_5']} of {stats['cells']} cells beyond 5 points, {stats['cells_over_10']} beyond 10"
        + (
            f", {stats['cells_unknown']} unknown (occluded before first seen, or in forms; as 0 % the mean would be {stats['mean_abs_error_unknown_as_0']:.1f})"
            if stats["cells_unknown"]
            else ""
        )
        + "; "
        f"registration within {stats.get('registration_error_max_m', float('nan')) * 100:.1f} cm of the true georeference",
        file=out,
    )
    return stats


def _scenario_name(base: str, preset: str, dates: list[str] | None) -> str:
    """A generated project's folder name: what it was generated with, so another preset or date list is
    never scored on an old folder."""
    suffix = "" if not dates else "-" + "-".join(d.replace("-", "") for d in dates)
    return f"{base}-{preset}{suffix}"


DEMO_NAME = "truax-creek-demo"


def demo_name(preset: str, dates: list[str] | None = None, design: str = "stl") -> str:
    """The demo project's one name: its folder, its project.toml name, its Dagster group (as underscores).
    The default demo is ``truax-creek-demo``; another preset, a subset of dates or the IFC design is another
    project (``truax-creek-demo-ifc``, ``truax-creek-demo-report``, ...)."""
    base = DEMO_NAME if design == "stl" else f"{DEMO_NAME}-{design}"
    if preset == "test" and not dates:
        return base
    name = _scenario_name(base, preset, dates)
    if len(name) > 63:  # project names are at most 63 characters: many dates are named by their hash
        import hashlib

        name = f"{base}-{preset}-{hashlib.sha256(','.join(dates).encode()).hexdigest()[:8]}"
    return name


def demo_folder(lake: Path, preset: str, dates: list[str] | None = None, design: str = "stl") -> Path:
    return Path(lake) / "demo" / demo_name(preset, dates, design)


def run_demo(
    lake: Path,
    preset: str = "test",
    method: str | None = None,
    out=None,
    dates: list[str] | None = None,
    design: str = "stl",
) -> int:
    """``progress-pipeline demo``: generate (or reuse) the demo project under the lake, run it like
    ``progress-pipeline run`` does, print it against truth and the plan. ``design = "ifc"``: the project holds
    the bridge as one IFC model (plan, precedence and georeference inside it) instead of STLs and CSVs."""
    import sys

    from ..orchestration.runner import run_in_lake
    from ..simulate import PRESETS, generate_demo_project

    out = out or sys.stdout
    if preset not in PRESETS:
        from ..errors import InputError

        raise InputError("--preset", f"unknown preset '{preset}'; choose one of {', '.join(PRESETS)}")
    folder = demo_folder(lake, preset, dates, design)
    if not (folder / "project.toml").is_file():
        started = time.perf_counter()
        generate_demo_project(folder, preset=preset, overwrite=True, dates=dates, design=design, name=folder.name)
        print(f"generated the demo project in {folder} ({time.perf_counter() - started:.0f} s)", file=sys.stderr)
    from .cli import print_inputs

    print_inputs(load_project(folder))
    started = time.perf_counter()
    result = run_in_lake(folder, Path(lake), method=method)
    print_demo(result, folder, out)
    print(f"(pipeline {time.perf_counter() - started:.0f} s; project folder {folder})", file=out)
    return 0


# ------------------------------------------------------------------------------------------ evaluate

SCENARIOS = {
    # name: generate_demo_project keyword arguments (beyond preset/seed)
    "demo": {},
    "noise-1cm": {"noise": 0.01},
    "noise-6cm": {"noise": 0.06},
    "passes-1": {"passes": 1},
    "passes-3": {"passes": 3},
    "drift-2x": {"drift": 2.0},
    "long-skewed": {"layout": "long-skewed"},
    "bearing-250": {"bearing": 250.0},  # the bridge pointing elsewhere in the scan CRS (coarse = auto)
}
SWEEP_DATES = ["2018-06-22", "2018-07-13", "2018-07-24", "2018-08-22", "2018-09-04"]


def evaluate(
    work: Path,
    methods: list[str],
    scenarios: list[str],
    dates: list[str] | None,
    preset: str = "test",
    log=None,
    coarse: list[str] | None = None,
) -> pd.DataFrame:
    """Run each method on each scenario (in-process, through the assets, one lake per run); one row each, per
    coarse registration mode in ``coarse`` (default: the project's, control points). An ``auto`` row also
    says how far its per-date transforms land from the control-point run's (max over design vertices)."""
    from ..orchestration.runner import run_in_lake
    from ..simulate import generate_demo_project

    rows = []
    for name in scenarios:
        folder = Path(work) / _scenario_name(name, preset, dates)
        if not (folder / "project.toml").is_file():
            generate_demo_project(folder, preset=preset, overwrite=True, dates=dates, **SCENARIOS[name])
        for method in methods:
            by_mode = {}
            for mode in coarse or [None]:
                project = load_project(folder, coarse=mode)
                started = time.perf_counter()
                try:
                    lake = Path(work) / "lakes" / f"{folder.name}-{method}-{project.config.registration.coarse}"
                    result = run_in_lake(folder, lake, method=method, coarse=mode)
                    seconds = time.perf_counter() - started
                    by_mode[mode] = (project, result)
                    _, stats = score_project(folder, result, project)
                    row = {
                        "scenario": name,
                        "method": method,
                        "coarse": project.config.registration.coarse,
                        **stats,
                        "seconds": round(seconds, 1),
                    }
                    if mode == "auto" and "control-points" in by_mode:
                        gap = transform_gaps(*by_mode["control-points"], project, result)
                        row["auto_vs_control_max_m"] = round(float(gap["gap_m"].max()), 4)
                        row["auto_vs_control_max_deg"] = round(float(gap["gap_deg"].max()), 4)
                except PipelineError as err:  # auto registration refusing a scenario is a result too
                    row = {
                        "scenario": name,
                        "method": method,
                        "coarse": project.config.registration.coarse,
                        "failed": str(err),
                    }
                rows.append(row)
                if log:
                    log(json.dumps(row))
    return pd.DataFrame(rows)


def transform_gaps(reference: Project, reference_result, other: Project, other_result) -> pd.DataFrame:
    """Per date: how far two runs' design -> scan transforms place the design apart (max over its vertices,
    in absolute scan coordinates: the two runs may use different local scan origins) and the angle between."""
    vertices = np.vstack([e.vertices for e in reference.elements])
    ref = reference_result.registration.set_index("scan_date")["transform"]
    rows = []
    for date, value in other_result.registration.set_index("scan_date")["transform"].items():
        if date not in ref.index:
            continue
        moved, degrees = pose_gap(
            parse_matrix(ref[date]), parse_matrix(value), vertices, other.scan_origin - reference.scan_origin
        )
        rows.append({"scan_date": date, "gap_m": moved, "gap_deg": degrees})
    return pd.DataFrame(rows)


def markdown_table(df: pd.DataFrame) -> str:
    """The table as markdown (docs/accuracy.md), empty cells where a value is missing."""
    return df.to_markdown(index=False, missingval="", floatfmt="g")
