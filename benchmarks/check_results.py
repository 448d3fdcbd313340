"""Before/after check for speed work: both methods on a fixed small demo must give the same results.

    .venv/bin/python benchmarks/check_results.py            # compare against benchmarks/baseline_results.json
    .venv/bin/python benchmarks/check_results.py --write    # (re)create the baseline (only before optimising!)

Tolerances (issue 6): default method POC within +-1 point, composite registration within 1 mm (the largest
displacement the two transforms give any virtual point); spr811 POC within +-1 point, registration within 1 mm.
Exit status 1 when anything differs beyond them.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from progress_pipeline.io.project import load_project  # noqa: E402
from progress_pipeline.orchestration.runner import run_in_lake  # noqa: E402
from progress_pipeline.simulate.demo import generate_demo_project  # noqa: E402
from progress_pipeline.stages import virtual_cloud  # noqa: E402

BASELINE = Path(__file__).with_name("baseline_results.json")
DATES = ["2018-06-22", "2018-07-13", "2018-08-22"]
METHODS = ("coverage", "spr811")
POC_TOLERANCE = 1.0  # percentage points
TRANSFORM_TOLERANCE = 0.001  # metres, max displacement of a virtual point between old and new transform


def compute(project_dir: Path) -> dict:
    project = load_project(project_dir)
    virtual = virtual_cloud(project.elements, project.config)
    lo, hi = virtual.points.min(axis=0), virtual.points.max(axis=0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    out = {"virtual_points": int(len(virtual.points)), "box_corners": corners.tolist(), "methods": {}}
    for method in METHODS:
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory() as lake:
            result = run_in_lake(project_dir, Path(lake), method=method)
        seconds = time.perf_counter() - t0
        poc = {
            f"{r.scan_date}/{r.element}": {
                "poc": float(r.poc),
                "poc_raw": None if np.isnan(r.poc_raw) else float(r.poc_raw),
                "detected": bool(r.detected),
            }
            for r in result.poc.itertuples()
        }
        reg = {
            r.scan_date: {
                "transform": [float(v) for v in r.transform.split()],
                "rmse_m": float(r.rmse_m),
                "points_matched": int(r.points_matched),
                "icp_iterations": int(r.icp_iterations),
            }
            for r in result.registration.itertuples()
        }
        out["methods"][method] = {"poc": poc, "registration": reg, "seconds": round(seconds, 2)}
        print(f"{method}: {seconds:.1f} s", file=sys.stderr)
    return out


def compare(base: dict, new: dict) -> list[str]:
    problems = []
    corners = np.asarray(base["box_corners"])
    corners_h = np.hstack([corners, np.ones((len(corners), 1))])
    for method in METHODS:
        b, n = base["methods"][method], new["methods"][method]
        for key, bv in b["poc"].items():
            nv = n["poc"].get(key)
            if nv is None:
                problems.append(f"{method} {key}: missing")
                continue
            if bv["detected"] != nv["detected"]:
                problems.append(f"{method} {key}: detected {bv['detected']} -> {nv['detected']}")
            if abs(bv["poc"] - nv["poc"]) > POC_TOLERANCE:
                problems.append(f"{method} {key}: poc {bv['poc']} -> {nv['poc']}")
            if (bv["poc_raw"] is None) != (nv["poc_raw"] is None) or (
                bv["poc_raw"] is not None and abs(bv["poc_raw"] - nv["poc_raw"]) > POC_TOLERANCE
            ):
                problems.append(f"{method} {key}: poc_raw {bv['poc_raw']} -> {nv['poc_raw']}")
        for date, br in b["registration"].items():
            nr = n["registration"].get(date)
            if nr is None:
                problems.append(f"{method} {date}: registration missing")
                continue
            tb = np.asarray(br["transform"]).reshape(4, 4)
            tn = np.asarray(nr["transform"]).reshape(4, 4)
            shift = float(np.max(np.linalg.norm((corners_h @ (tn - tb).T)[:, :3], axis=1)))
            status = "ok" if shift <= TRANSFORM_TOLERANCE else "DIFFERS"
            print(
                f"{method} {date}: transform change {shift * 1000:.3f} mm ({status}); rmse {br['rmse_m']:.5f} -> {nr['rmse_m']:.5f};"
                f" matched {br['points_matched']} -> {nr['points_matched']}; iterations {br['icp_iterations']} -> {nr['icp_iterations']}"
            )
            if shift > TRANSFORM_TOLERANCE:
                problems.append(f"{method} {date}: transform moved {shift * 1000:.2f} mm")
        same = sum(1 for k, bv in b["poc"].items() if k in n["poc"] and bv["poc_raw"] == n["poc"][k]["poc_raw"])
        print(f"{method}: {same}/{len(b['poc'])} raw POC values identical; {b['seconds']} s -> {n['seconds']} s")
    return problems


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="write the baseline instead of comparing")
    parser.add_argument("--baseline", type=Path, default=BASELINE)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        project_dir = generate_demo_project(Path(tmp) / "demo", preset="test", dates=DATES, overwrite=True)
        new = compute(project_dir)
    if args.write:
        args.baseline.write_text(json.dumps(new, indent=1, sort_keys=True) + "\n")
        print(f"wrote {args.baseline}")
        return 0
    problems = compare(json.loads(args.baseline.read_text()), new)
    if problems:
        print("RESULTS CHANGED:\n  " + "\n  ".join(problems))
        return 1
    print("results unchanged (within tolerance)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
