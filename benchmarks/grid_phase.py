"""How much the default method's answer depends on where its thinning grid happens to lie.

    .venv/bin/python benchmarks/grid_phase.py [--phases 8] [--dates 2018-06-22 2018-07-13 2018-08-22] [--work DIR]

The fine registration thins the scan to one point per 10 cm voxel (``[coverage] registration_voxel``). The
grid's boundaries sit ``[coverage] registration_grid_phase`` past multiples of the voxel in the local frame
(until issue 19 they started at the crop's corner, which moves with the coarse pose and the crop margin). Where
they lie is arbitrary, so a result that changes with it is fragile. For each demo date (test preset) the date is
read once and registered, segmented and measured at the default phase and at ``--phases`` random phases
(uniform in the voxel), and the spread printed: the registration error against the simulator's truth, and per
element the POC range over the phases. A method that does not depend on the phase prints one value per cell."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from progress_pipeline import stages  # noqa: E402
from progress_pipeline.io.project import load_project  # noqa: E402
from progress_pipeline.method import build_method  # noqa: E402
from progress_pipeline.method.transforms import pose_gap  # noqa: E402
from progress_pipeline.simulate.demo import generate_demo_project  # noqa: E402
from progress_pipeline.tools.evaluation import true_transforms  # noqa: E402

DATES = ["2018-06-22", "2018-07-13", "2018-08-22"]


def with_phase(config, phase):
    return config.model_copy(
        update={"coverage": config.coverage.model_copy(update={"registration_grid_phase": tuple(phase)})}
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phases", type=int, default=8, help="random phases besides the default (8)")
    ap.add_argument("--dates", nargs="+", default=DATES)
    ap.add_argument("--work", type=Path, default=Path("/tmp/grid_phase"), help="where the demo project is written")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    folder = args.work / "demo"
    if not (folder / "project.toml").exists():
        generate_demo_project(folder, preset="test", dates=args.dates, overwrite=True)
    project = load_project(folder)
    config = project.config
    virtual = stages.virtual_cloud(project.elements, config)
    coarse = stages.coarse_registration(
        config, project.control_points, project.epochs, project.scan_origin, virtual, folder / "scans"
    )
    box = stages.scan_box(virtual, coarse)
    truth = true_transforms(project)
    vertices = np.vstack([e.vertices for e in project.elements])
    rng = np.random.default_rng(args.seed)
    voxel = config.coverage.registration_voxel
    phases = [np.asarray(config.coverage.registration_grid_phase)] + [
        rng.uniform(0, voxel, 3) for _ in range(args.phases)
    ]
    rows, started = [], time.perf_counter()
    for epoch in (e for e in project.epochs if e.key in args.dates):
        scan = stages.ingest(epoch, config, project.scan_origin, box)
        for k, phase in enumerate(phases):
            method = build_method(with_phase(config, phase))
            registration = stages.register(method, virtual, scan, coarse)
            segments = stages.segment(method, virtual, registration, scan)
            raw = stages.measure(method, virtual, registration, segments, scan, project.elements)
            error_m, _ = pose_gap(truth[epoch.key], registration.transform, vertices)
            for _, r in raw.iterrows():
                rows.append((epoch.key, k, error_m * 1000, r["element"], r["poc_raw"], r["status"]))
    df = pd.DataFrame(rows, columns=["date", "phase", "error_mm", "element", "poc", "status"])
    per_date = df.groupby("date").agg(
        error_min_mm=("error_mm", "min"), error_max_mm=("error_mm", "max"), error_default_mm=("error_mm", "first")
    )
    print(f"{len(phases)} phases ({args.phases} random + the default), {time.perf_counter() - started:.0f} s\n")
    print(per_date.round(1).to_markdown())
    errors = df.groupby(["date", "phase"])["error_mm"].first().unstack("phase")
    print("\nregistration error (mm) per phase\n")
    print(errors.round(1).to_markdown())
    cells = df.assign(poc=df["poc"].fillna(-1)).groupby(["date", "element"])["poc"]
    spread = pd.DataFrame({"default phase": cells.first(), "min": cells.min(), "max": cells.max()})
    moved = spread[spread["max"] != spread["min"]]
    print(f"\ncells whose POC depends on the phase: {len(moved)} of {len(spread)} (-1: unknown at that phase)\n")
    print(moved.to_markdown() if len(moved) else "(none)")
    status = df.groupby(["date", "element"])["status"].nunique()
    print(f"\ncells whose status depends on the phase: {int((status > 1).sum())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
