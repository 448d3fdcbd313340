"""Dates in parallel, measured: a backfill of four demo dates handed to the Dagster daemon with K = 1 and K = 2
dates at once, on the production instance (deploy/dagster.yaml on a real PostgreSQL, a moto S3 server for the
steps' logs), a code server launching the runs and the daemon, as docker-compose runs them.

    .venv/bin/python benchmarks/parallel_dates.py [--k 1,2] [--dates ...] [--preset test] [--work DIR]

Prints one row per K: wall time of the backfill (submitted -> completed) and of its dates (first date run
started -> last ended), CPU seconds (user + sys) of every process of the deployment in that time, peak
resident memory of one date run and of all date runs at once, the load average before and after (the
machine may be shared: CPU seconds and load say how much of it the backfill had). docs/performance.md
keeps the table.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from progress_pipeline_tests import servers  # noqa: E402 - the same servers the production tests start

DATES = ["2018-07-24", "2018-08-01", "2018-08-14", "2018-08-22"]


class Sampler(threading.Thread):
    """Every 0.5 s: resident memory of each run worker under ``roots`` (the code server starts each run as a
    multiprocessing child: ``spawn_main`` in its command line)."""

    def __init__(self, roots: list[psutil.Process]):
        super().__init__(daemon=True)
        self.roots, self.stop = roots, threading.Event()
        self.peak_one = self.peak_all = 0

    def run(self):
        while not self.stop.is_set():
            workers = []
            for root in self.roots:
                try:
                    for p in root.children(recursive=True):
                        try:
                            if "spawn_main" in " ".join(p.cmdline()):
                                workers.append(p.memory_info().rss)
                        except (psutil.NoSuchProcess, psutil.AccessDenied):
                            pass
                except psutil.NoSuchProcess:
                    pass
            if workers:
                self.peak_one = max(self.peak_one, max(workers))
                self.peak_all = max(self.peak_all, sum(workers))
            time.sleep(0.5)


def cpu_seconds(roots: list[psutil.Process]) -> float:
    """user + sys of the processes under ``roots`` and of their children that have ended (waited for)."""
    total = 0.0
    for root in roots:
        try:
            procs = [root, *root.children(recursive=True)]
        except psutil.NoSuchProcess:
            continue
        for p in procs:
            try:
                t = p.cpu_times()
                total += t.user + t.system + t.children_user + t.children_system
            except psutil.NoSuchProcess:
                pass
    return total


def one_backfill(k: int, project: Path, pg: servers.Postgres, s3: servers.S3Server, work: Path, dates) -> dict:
    import dagster as dg

    from progress_pipeline.io.lake import Lake
    from progress_pipeline.orchestration.backfills import wait_for_backfill

    base = work / f"k{k}"
    base.mkdir(parents=True, exist_ok=True)
    home = servers.deploy_home(base / "dagster_home", repo=REPO)
    lake = base / "lake"
    from progress_pipeline.io.project import load_project

    project_name = load_project(project).config.name
    Lake(lake).register_project(project, project_name)  # a fresh lake per K: every date computed anew
    env = {
        **os.environ,
        **s3.env,
        "DAGSTER_HOME": str(home),
        "DAGSTER_PG_URL": pg.database_url(f"bench_k{k}_{int(time.time())}"),
        "DAGSTER_COMPUTE_LOGS_BUCKET": "logs",
        "PROGRESS_PIPELINE_LAKE": str(lake),
    }
    port = servers.free_port()
    workspace = servers.grpc_workspace(base / "workspace.yaml", port)
    code = servers.start_code_server(port, env, base, REPO)
    servers.wait_for_port(port, 180, code.proc)
    daemon = servers.start_service("daemon", ["dagster-daemon", "run", "-w", str(workspace)], env, base, REPO)
    roots = [psutil.Process(code.proc.pid), psutil.Process(daemon.proc.pid)]
    try:
        time.sleep(10)  # the daemon's first iterations (sensor history tick) before the clock starts
        load_before = os.getloadavg()
        cpu0, t0 = cpu_seconds(roots), time.perf_counter()
        sampler = Sampler(roots)
        sampler.start()
        submitted = subprocess.run(
            [str(Path(sys.executable).with_name("progress-pipeline")), "backfill", project_name, "--submit"]
            + ["--parallel", str(k), "--dates", ",".join(dates)],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        backfill_id = submitted.stdout.split()[1]
        os.environ.update({key: env[key] for key in ("DAGSTER_HOME", "DAGSTER_PG_URL", "DAGSTER_COMPUTE_LOGS_BUCKET")})
        with dg.DagsterInstance.get() as instance:
            outcome = wait_for_backfill(instance, backfill_id, dates, poll_seconds=1.0, timeout_seconds=7200)
            wall = time.perf_counter() - t0
            cpu = cpu_seconds(roots) - cpu0
            records = instance.get_run_records(filters=dg.RunsFilter(tags={"dagster/backfill": backfill_id}))
            dated = [r for r in records if r.dagster_run.tags.get("dagster/partition")]
            dates_wall = max(r.end_time for r in dated) - min(r.start_time for r in dated)
            per_date = sorted(r.end_time - r.start_time for r in dated)
        sampler.stop.set()
        sampler.join()
        return {
            "k": k,
            "status": outcome.status,
            "wall_s": wall,
            "dates_wall_s": dates_wall,
            "date_run_s": per_date,
            "cpu_s": cpu,
            "peak_one_gb": sampler.peak_one / 2**30,
            "peak_all_gb": sampler.peak_all / 2**30,
            "load_before": load_before[0],
            "load_after": os.getloadavg()[0],
        }
    finally:
        daemon.stop()
        code.stop()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--k", default="1,2", help="comma-separated dates-at-once to measure")
    parser.add_argument("--dates", default=",".join(DATES))
    parser.add_argument("--preset", default="test")
    parser.add_argument("--work", default="/tmp/progress_pipeline_parallel_dates")
    args = parser.parse_args(argv)
    from progress_pipeline.simulate import generate_demo_project

    work = Path(args.work)
    dates = args.dates.split(",")
    project = work / f"demo-{args.preset}"
    if not (project / "project.toml").is_file():
        generate_demo_project(project, preset=args.preset, dates=dates, overwrite=True)
    rows = []
    with servers.postgres_server() as pg, servers.s3_server(work) as s3:
        s3.create_bucket("logs")
        for k in [int(x) for x in args.k.split(",")]:
            row = one_backfill(k, project, pg, s3, work, dates)
            rows.append(row)
            print(row, file=sys.stderr, flush=True)
    print(f"\n{len(dates)} demo dates ({args.preset} preset), {os.cpu_count()} cores")
    print(
        "| K | status | backfill wall s | dates wall s | date runs s | CPU user+sys s | peak RSS one date run GB | peak RSS all date runs GB | load avg before -> after |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        runs = ", ".join(f"{s:.0f}" for s in r["date_run_s"])
        print(
            f"| {r['k']} | {r['status']} | {r['wall_s']:.0f} | {r['dates_wall_s']:.0f} | {runs} | {r['cpu_s']:.0f} | "
            f"{r['peak_one_gb']:.2f} | {r['peak_all_gb']:.2f} | {r['load_before']:.1f} -> {r['load_after']:.1f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
