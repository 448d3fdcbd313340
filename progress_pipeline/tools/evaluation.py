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
    from ..io.lake import Lake

    folder = demo_folder(Lake(lake).root, preset, dates, design)  # on disk: the lake folder, or an S3 lake's cache
    if not (folder / "project.toml").is_file():
        started = time.perf_counter()
        generate_demo_project(folder, preset=preset, overwrite=True, dates=dates, design=design, name=folder.name)
        print(f"generated the demo project in {folder} ({time.perf_counter() - started:.0f} s)", file=sys.stderr)
    from .cli import print_inputs

    print_inputs(load_project(folder))
    started = time.perf_counter()
    result = run_in_lake(folder, lake, method=method)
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


# ------------------------------------------------------------------------------------------ the bridge family (issue 13)

FAMILY_CELL_COLUMNS = ["kind", "direction", "category", "screened_share", "top_share"]


def family_folder(work: Path, seed: int, points_per_epoch: int | None = None) -> Path:
    """A family bridge's project folder under ``work``: named by seed, generator version and (when not the
    generator's own) point count, so that another generator or density never scores an old folder."""
    from ..simulate.family import GENERATOR_VERSION

    suffix = "" if points_per_epoch is None else f"-p{int(points_per_epoch)}"
    return Path(work) / f"family-{seed}-v{GENERATOR_VERSION}{suffix}"


def ensure_family_project(work: Path, seed: int, log=None, points_per_epoch: int | None = None) -> tuple[Path, float]:
    """The bridge's folder, generated if missing (into a temporary sibling, then moved into place, so that an
    interrupted run never leaves a half-written folder to be scored). Returns (folder, seconds spent)."""
    import shutil

    from ..simulate.family import generate_family_project

    folder = family_folder(work, seed, points_per_epoch)
    if (folder / "truth" / "scenario.json").is_file():
        return folder, 0.0
    partial = folder.with_name(folder.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)
    started = time.perf_counter()
    generate_family_project(partial, seed, points_per_epoch=points_per_epoch)
    if folder.exists():
        shutil.rmtree(folder)
    partial.rename(folder)
    seconds = time.perf_counter() - started
    if log:
        log(json.dumps({"generated": folder.name, "seconds": round(seconds, 1)}))
    return folder, seconds


def read_family_truth(project_dir: Path) -> pd.DataFrame:
    truth = pd.read_csv(Path(project_dir) / "truth" / "truth.csv", dtype={"date": str})
    return truth.rename(columns={"date": "scan_date"})


def _bridge_facts(project_dir: Path) -> dict:
    scenario = json.loads((Path(project_dir) / "truth" / "scenario.json").read_text())
    p = scenario["params"]
    passes = scenario["passes"]
    return {
        "spans": len(p["spans"]),
        "length_m": round(sum(p["spans"]), 1),
        "width_m": p["width"],
        "skew_deg": p["skew_deg"],
        "superstructure": p["superstructure"],
        "abutment": p["abutment"],
        "wingwalls": p["wingwalls"],
        "pier": p["pier"] if len(p["spans"]) > 1 else "",
        "staged": p["staged"],
        "elements": len(scenario["elements"]),
        "units": p["units"],
        "crs": p["crs"],
        "coarse": p["coarse"],
        "dates": len(scenario["dates"]),
        "points_per_epoch": scenario["points_per_epoch"],
        "passes": f"{len(passes) / len(scenario['dates']):.1f}",
        "drives": " ".join(sorted({f"{q['line']}-{q['side']}" for q in passes})),
        "noise_m": p["noise"],
    }


def evaluate_family(
    work: Path,
    set_name: str,
    methods: list[str],
    seeds: list[int] | None = None,
    log=None,
    coarse: str | None = None,
    points_per_epoch: int | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Generate (or reuse) every bridge of a family set and score each method on it (``points_per_epoch``:
    another density than the generator's, for a quicker look; the documented baseline uses the default).

    Returns (cells, bridges): one row per element, date and method (POC, truth, error, category, status, the
    date's registration error), and one per bridge and method (its facts, the summary against truth, seconds)."""
    from ..errors import InputError
    from ..orchestration.runner import run_in_lake
    from ..simulate.family import SETS, patterns_present

    if set_name not in SETS:
        raise InputError("--set", f"unknown set '{set_name}'; choose one of {', '.join(SETS)}")
    chosen = list(SETS[set_name]) if not seeds else list(seeds)
    cells, bridges = [], []
    for seed in chosen:
        folder, gen_seconds = ensure_family_project(work, seed, log, points_per_epoch)
        truth = read_family_truth(folder)
        facts = _bridge_facts(folder)
        present = [k for k, v in patterns_present(truth.rename(columns={"scan_date": "date"})).items() if v]
        for method in methods:
            project = load_project(folder, coarse=coarse)
            started = time.perf_counter()
            row = {"set": set_name, "seed": seed, "method": method, **facts, "patterns": " ".join(present)}
            try:
                lake = Path(work) / "lakes" / f"{folder.name}-{method}-{project.config.registration.coarse}"
                result = run_in_lake(folder, lake, method=method, coarse=coarse, report=False, keep_going=True)
            except PipelineError as err:  # no date measured (or no roll-up): every cell counts as unknown
                row.update({"failed": str(err), "seconds": round(time.perf_counter() - started, 1)})
                bridges.append(row)
                part = truth[["element", "scan_date", "true_poc", *FAMILY_CELL_COLUMNS]].copy()
                part["poc"], part["error"] = np.nan, np.nan
                part.insert(0, "method", method)
                part.insert(0, "seed", seed)
                cells.append(part)
                if log:
                    log(json.dumps(row))
                continue
            seconds = time.perf_counter() - started
            # truth first: a refused date is a result too, its cells count as unknown (no POC row)
            compared = truth[["element", "scan_date", "true_poc", *FAMILY_CELL_COLUMNS]].merge(
                result.poc, on=["element", "scan_date"], how="left"
            )
            compared["error"] = compared["poc"] - compared["true_poc"]
            keep = ["element", "scan_date", "poc", "poc_raw", "true_poc", "error", *FAMILY_CELL_COLUMNS]
            keep += [c for c in ("status", "confidence") if c in compared.columns]
            reg = registration_errors(project, result.registration)
            part = compared[keep].merge(reg[["scan_date", "registration_error_m"]], on="scan_date", how="left")
            part.insert(0, "method", method)
            part.insert(0, "seed", seed)
            cells.append(part)
            stats = summary(compared, reg)
            row.update({**stats, "seconds": round(seconds, 1), "generate_seconds": round(gen_seconds, 1)})
            if result.refused:  # how many dates, and the first one's reason
                first = next(iter(result.refused.items()))
                row["refused"] = f"{len(result.refused)} of {truth['scan_date'].nunique()}: {first[0]}: {first[1]}"
            bridges.append(row)
            if log:
                log(json.dumps(row))
    return (pd.concat(cells, ignore_index=True) if cells else pd.DataFrame()), pd.DataFrame(bridges)


def cell_stats(cells: pd.DataFrame) -> dict:
    """mean |POC - truth| over the cells with a value, max, cells beyond 10 points, unknown share."""
    err = cells["error"].abs()
    unknown = cells["poc"].isna()
    n = len(cells)
    return {
        "cells": n,
        "mean_abs_error": round(float(err.mean()), 2) if (~unknown).any() else float("nan"),
        "max_abs_error": round(float(err.max()), 1) if (~unknown).any() else float("nan"),
        "cells_over_10": int((err > 10).sum()),
        "share_over_10_pct": round(100.0 * float((err > 10).sum()) / max(n, 1), 1),
        "unknown": int(unknown.sum()),
        "unknown_pct": round(100.0 * float(unknown.sum()) / max(n, 1), 1),
    }


def family_tables(cells: pd.DataFrame, bridges: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """The tables of docs/accuracy.md's family section: per bridge, aggregated, per category (per method)."""
    from ..simulate.family import CATEGORIES, PATTERNS
    from ..simulate.family.truth import pattern_masks

    composition_cols = ["seed", "spans", "length_m", "width_m", "skew_deg", "superstructure", "abutment", "wingwalls"]
    composition_cols += ["pier", "staged", "elements", "units", "crs", "coarse", "dates", "points_per_epoch"]
    composition_cols += ["passes", "drives", "noise_m", "patterns"]
    composition = bridges.drop_duplicates("seed")[[c for c in composition_cols if c in bridges.columns]]
    per_bridge_cols = ["seed", "method", "cells", "cells_unknown", "mean_abs_error", "max_abs_error"]
    per_bridge_cols += ["cells_over_10", "registration_error_max_m", "seconds", "refused", "failed"]
    per_bridge = bridges[[c for c in per_bridge_cols if c in bridges.columns]].copy()
    for c in ("cells", "cells_unknown", "cells_over_10"):
        if c in per_bridge.columns:
            per_bridge[c] = per_bridge[c].astype("Int64")
    for c in ("refused", "failed"):  # the reason, short: the first clause of the one-line error
        if c in per_bridge.columns:
            per_bridge[c] = per_bridge[c].map(lambda v: v.split(";")[0] if isinstance(v, str) else v)
    aggregate = pd.DataFrame([{"method": m, **cell_stats(group)} for m, group in cells.groupby("method", sort=False)])
    failed = set(bridges.loc[bridges["failed"].notna(), "seed"]) if "failed" in bridges.columns else set()
    common = cells[~cells["seed"].isin(failed)]
    aggregate_common = pd.DataFrame(
        [{"method": m, **cell_stats(group)} for m, group in common.groupby("method", sort=False)]
    )
    by_category = []
    for category in CATEGORIES:
        for method, group in cells[cells["category"] == category].groupby("method", sort=False):
            by_category.append({"category": category, "method": method, **cell_stats(group)})
    by_pattern = []
    masks = {}
    for (_, _), group in cells.groupby(["seed", "method"], sort=False):
        for name, mask in pattern_masks(group.rename(columns={"scan_date": "date"})).items():
            masks.setdefault(name, []).append(group[mask])
    for name in PATTERNS:
        chosen = pd.concat(masks.get(name, []) or [cells.iloc[0:0]])
        for method, group in chosen.groupby("method", sort=False):
            by_pattern.append({"pattern": name, "method": method, **cell_stats(group)})
    return {
        "aggregate_common": aggregate_common if failed else aggregate.iloc[0:0],
        "patterns": pd.DataFrame(by_pattern),
        "composition": composition,
        "bridges": per_bridge,
        "aggregate": aggregate,
        "categories": pd.DataFrame(by_category),
    }


def family_markdown(set_name: str, tables: dict[str, pd.DataFrame], bridges: pd.DataFrame) -> str:
    seconds = bridges.groupby("method")["seconds"].sum() if "seconds" in bridges else pd.Series(dtype=float)
    timing = ", ".join(f"{m} {s / 60:.1f} min" for m, s in seconds.items())
    failed = bridges[bridges["failed"].notna()] if "failed" in bridges.columns else bridges.iloc[0:0]
    lines = [
        f"### Set `{set_name}`: {bridges['seed'].nunique()} bridges",
        "",
        "Aggregated over every cell (element x date):",
        "",
        markdown_table(tables["aggregate"]),
        "",
    ]
    if len(tables["aggregate_common"]):
        lines += [
            "A method that measured no date of a bridge (or built no roll-up) leaves all its cells unknown; over "
            "the bridges every method scored:",
            "",
            markdown_table(tables["aggregate_common"]),
            "",
        ]
    lines += [
        "Per category (truth.csv's `category`; simulate/family/truth.py):",
        "",
        markdown_table(tables["categories"]),
        "",
        "Per pattern of issue 13 (the cells showing it, simulate/family/truth.PATTERNS):",
        "",
        markdown_table(tables["patterns"]),
        "",
        "Per bridge:",
        "",
        markdown_table(tables["bridges"]),
        "",
        "The bridges (patterns: issue 13's situations present in the truth, simulate/family/truth.PATTERNS):",
        "",
        markdown_table(tables["composition"]),
        "",
        f"Scoring time (sum over bridges): {timing}.",
    ]
    refused = bridges[bridges["refused"].notna()] if "refused" in bridges.columns else bridges.iloc[0:0]
    if len(refused):
        lines += ["", "Dates refused (their cells count as unknown; how many, then the first):", ""] + [
            f"- {r['seed']} {r['method']}: {r['refused']}" for _, r in refused.iterrows()
        ]
    if len(failed):
        lines += ["", "Failed runs:", ""] + [
            f"- {r['seed']} {r['method']}: {r['failed']}" for _, r in failed.iterrows()
        ]
    return "\n".join(lines) + "\n"
