"""A new scan date on a many-date project (docs/performance.md, "A new scan date, incrementally"; issue 16).

Builds the demo's test preset (nine dates, ~0.5 M points each) and adds dates after its last one, each a copy
of 2018-10-22's scan files (the finished bridge) a week apart, with that date's plan in schedule.csv; then
``progress-pipeline run --export`` three times on one lake: every date but the last (a fresh lake), with the
last date's files added, and with nothing new. Per command: wall and CPU (user + sys of the process), the
Dagster runs it made (their wall times from the instance's run stats) and the report files it wrote again.

    .venv/bin/python benchmarks/many_dates.py --work /tmp/many [--dates 20]

``--work`` is emptied first. The command is the installed one run with this checkout first on PYTHONPATH.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from progress_pipeline.orchestration.instance import open_instance  # noqa: E402
from progress_pipeline.simulate.demo import generate_demo_project  # noqa: E402

LAST_DEMO_DATE = dt.date(2018, 10, 22)


def build(work: Path, n_dates: int) -> tuple[Path, list[Path]]:
    """The project folder with ``n_dates`` - 1 dates (the plan for all), and the last date's files apart."""
    project = generate_demo_project(work / "project", preset="test", overwrite=True)
    shutil.rmtree(project / "truth")
    added = [LAST_DEMO_DATE + dt.timedelta(days=7 * k) for k in range(1, n_dates - 8)]
    schedule = pd.read_csv(project / "schedule.csv", dtype=str)
    plan = schedule[schedule["date"] == LAST_DEMO_DATE.isoformat()]
    rows = [schedule, *(plan.assign(date=d.isoformat()) for d in added)]
    pd.concat(rows).to_csv(project / "schedule.csv", index=False, lineterminator="\n")
    last = []
    for d in added:
        for f in sorted((project / "scans").glob(f"{LAST_DEMO_DATE.isoformat()}_*")):
            name = f.name.replace(LAST_DEMO_DATE.isoformat(), d.isoformat())
            target = work / name if d == added[-1] else project / "scans" / name
            shutil.copyfile(f, target)
            if d == added[-1]:
                last.append(target)
    return project, last


def run(project: Path, lake: Path, export: Path) -> dict:
    """``run --export`` in a child process: wall, CPU, the Dagster runs it made, the report files it wrote."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    command = [str(Path(sys.executable).with_name("progress-pipeline")), "run", str(project), "--lake", str(lake)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start, t0 = time.time(), time.perf_counter()
    subprocess.run([*command, "--export", str(export)], check=True, env=env, capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    runs = []
    with open_instance(lake) as instance:
        for record in instance.get_run_records():
            stats = instance.get_run_stats(record.dagster_run.run_id)
            if stats.start_time and stats.start_time >= start:
                job = record.dagster_run.job_name
                part = record.dagster_run.tags.get("dagster/partition", "")
                runs.append((stats.start_time, stats.end_time - stats.start_time, job, part))
    rewritten = sorted(
        p.relative_to(lake / "reports").as_posix()
        for p in (lake / "reports").rglob("*")
        if p.is_file() and not p.name.startswith(".") and p.stat().st_mtime >= start
    )
    return {"wall": wall, "cpu": cpu, "runs": sorted(runs), "rewritten": rewritten, "load": os.getloadavg()}


def show(title: str, r: dict) -> None:
    dates = [w for _, w, job, _ in r["runs"] if job.endswith("_scan_dates_job")]
    print(f"\n{title}: {r['wall']:.1f} s wall, {r['cpu']:.1f} CPU s (load {r['load'][0]:.1f})")
    for _, w, job, part in r["runs"]:
        print(f"  {w:6.1f} s  {job} {part}")
    if dates:
        print(
            f"  date runs: {len(dates)}, sum {sum(dates):.1f} s; the command beyond them {r['wall'] - sum(dates):.1f} s"
        )
    pages = [f for f in r["rewritten"] if f.endswith(".html")]
    print(f"  report files written: {len(r['rewritten'])}; pages: {', '.join(pages) or 'none'}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--dates", type=int, default=20, help="dates of the project, at least 10 (default 20)")
    args = parser.parse_args()
    if args.dates < 10:
        parser.error("--dates must be at least 10 (the demo's nine and one added)")
    shutil.rmtree(args.work, ignore_errors=True)
    args.work.mkdir(parents=True)
    project, last = build(args.work, args.dates)
    lake, export = args.work / "lake", args.work / "export"
    show(f"{args.dates - 1} dates, fresh lake", run(project, lake, export))
    for f in last:
        shutil.copyfile(f, project / "scans" / f.name)
    show(f"date {args.dates} added", run(project, lake, export))
    show("nothing new", run(project, lake, export))
    return 0


if __name__ == "__main__":
    sys.exit(main())
