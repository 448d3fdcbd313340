"""One scan date through the Dagster daemon against the same date in-process (docs/performance.md, "Runs
through the daemon"; issue 17).

In-process: the command line's path (``instance.execute_job`` of ``<project>_scan_dates_job``, as ``run`` and
``backfill`` do), CPU from ``getrusage`` around the run, once in a process that has already imported everything
(warm) and once in a fresh Python that imports, builds the definitions and runs the date (cold: what a
command-line run of the date pays, and what a run worker must pay too).
Through the daemon: ``dagster job launch`` queues the same job and partition in the shipped instance
configuration, ``dagster-daemon`` dequeues and launches it (DefaultRunLauncher: a run worker process of its
own); the run worker's CPU and peak resident memory (VmHWM) are sampled from /proc until it exits. Each with
the executor given (``in_process``, the definitions' default since main 8e52c48, or ``multiprocess``, one
process per step as before).

    .venv/bin/python benchmarks/daemon_vs_inprocess.py --work /tmp/daemon-bench [--date 2018-07-24] [--repeat 2]
        [--points 6000000] [--executors in_process,multiprocess]   (--executors "": in-process and start only)
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from progress_pipeline.io.lake import Lake  # noqa: E402
from progress_pipeline.orchestration.instance import execute_job, open_instance, prepare_home  # noqa: E402
from progress_pipeline.orchestration.runner import register_project_folder, run_config  # noqa: E402

LOCATION = """import dagster as dg
from progress_pipeline.orchestration.definitions import build_definitions
defs = build_definitions(executor=dg.{executor}_executor)
"""
WORKSPACE = """load_from:
  - python_file:
      relative_path: location_{executor}.py
      attribute: defs
      location_name: progress_pipeline
"""


def load() -> str:
    return " ".join(f"{v:.1f}" for v in os.getloadavg())


def in_process(lake: Lake, project: str, date: str) -> dict:
    from progress_pipeline.orchestration.definitions import build_definitions, job_names

    job = build_definitions(lake.root).resolve_job_def(job_names(project)["dates"])
    with open_instance(lake.root) as instance:
        before, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        result = execute_job(instance, job, partition=date, run_config=run_config(lake))
        wall, after = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF)
    assert result.success
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "load": load()}


COLD_RUN = """import sys
from progress_pipeline.io.lake import Lake
from progress_pipeline.orchestration.definitions import build_definitions, job_names
from progress_pipeline.orchestration.instance import execute_job, open_instance
from progress_pipeline.orchestration.runner import run_config
lake = Lake(sys.argv[1])
job = build_definitions(lake.root).resolve_job_def(job_names(sys.argv[2])["dates"])
with open_instance(lake.root) as instance:
    assert execute_job(instance, job, partition=sys.argv[3], run_config=run_config(lake)).success
"""


def in_process_cold(lake: Lake, project: str, date: str) -> dict:
    """The same date in-process as the command line runs it: a fresh Python that imports everything, builds the
    definitions and executes the job once (what ``progress-pipeline run`` pays for a date, without its own
    project checks), wall from the interpreter's start to its exit, CPU of that process."""
    before, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    subprocess.run([sys.executable, "-c", COLD_RUN, str(lake.root), project, date], check=True, cwd=REPO)
    wall, after = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "load": load()}


STARTUP = """import resource, sys
from progress_pipeline.orchestration.definitions import build_definitions
build_definitions(sys.argv[1]).resolve_job_def(sys.argv[2])
import laspy, open3d, scipy.spatial  # what the steps import on first use
r = resource.getrusage(resource.RUSAGE_SELF)
print(r.ru_utime + r.ru_stime)
"""


def worker_start(lake: Lake, project: str) -> dict:
    """What a run worker pays before its first step: a fresh Python importing the package, Dagster and the
    steps' libraries and building the definitions (the code server spawns each run worker; nothing is
    preloaded)."""
    from progress_pipeline.orchestration.definitions import job_names

    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", STARTUP, str(lake.root), job_names(project)["dates"]],
        check=True, capture_output=True, text=True, cwd=REPO,
    )  # fmt: skip
    return {"wall_s": time.perf_counter() - t0, "cpu_s": float(out.stdout.split()[-1]), "load": load()}


def _workers(root: psutil.Process, before: set[int]) -> list[psutil.Process]:
    """The run's own processes: the daemon's descendants started after the launch that are multiprocessing
    children (the run worker, spawned by the code server, and with the multiprocess executor its step
    processes). Not a code server the daemon may restart meanwhile, nor the resource tracker."""
    out = []
    for p in root.children(recursive=True):
        try:
            if p.pid not in before and "spawn_main" in " ".join(p.cmdline()):
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def through_daemon(work: Path, lake: Lake, project: str, date: str, executor: str) -> dict:
    from progress_pipeline.orchestration.definitions import job_names

    # a fresh instance each round: one kept from an earlier round has a date run its roll-up sensor would roll up
    # as soon as the daemon starts, a run that competes with the one measured
    shutil.rmtree(work / f"home_{executor}", ignore_errors=True)
    home = prepare_home(work / f"home_{executor}")
    (work / f"location_{executor}.py").write_text(LOCATION.format(executor=executor))
    workspace = work / f"workspace_{executor}.yaml"
    workspace.write_text(WORKSPACE.format(executor=executor))
    env = {**os.environ, "DAGSTER_HOME": str(home), "PROGRESS_PIPELINE_LAKE": str(lake.root)}
    bin_dir = Path(sys.executable).parent
    with open(work / f"daemon_{executor}.log", "w") as log:
        daemon = subprocess.Popen(
            [str(bin_dir / "dagster-daemon"), "run", "-w", str(workspace)],
            env=env, cwd=home, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
    try:
        time.sleep(15)  # the daemon loads the code location first
        root = psutil.Process(daemon.pid)
        before = {p.pid for p in root.children(recursive=True)}
        launched = time.time()
        subprocess.run(
            [str(bin_dir / "dagster"), "job", "launch", "-w", str(workspace), "-j", job_names(project)["dates"],
             "--tags", json.dumps({"dagster/partition": date})],
            env=env, cwd=home, check=True, capture_output=True,
        )  # fmt: skip
        cpu, peak, seen, polls = {}, {}, False, 0
        import dagster as dg

        ended = (dg.DagsterRunStatus.SUCCESS, dg.DagsterRunStatus.FAILURE)
        with open_instance_at(home) as instance:
            while True:
                for p in _workers(root, before):
                    try:
                        t = p.cpu_times()
                        cpu[p.pid] = t.user + t.system  # each process its own: steps are sampled too
                        with open(f"/proc/{p.pid}/status") as f:
                            hwm = next(int(line.split()[1]) for line in f if line.startswith("VmHWM"))
                        peak[p.pid] = max(peak.get(p.pid, 0), hwm)
                        seen = True
                    except (psutil.NoSuchProcess, FileNotFoundError, StopIteration):
                        pass
                polls += 1
                if polls % 10 == 0:
                    records = instance.get_run_records(limit=1)
                    if records and records[0].dagster_run.status in ended:
                        record = records[0]
                        break
                time.sleep(0.1)
        assert seen and record.dagster_run.status == dg.DagsterRunStatus.SUCCESS, record.dagster_run.status
        return {
            "run_s": record.end_time - record.start_time,  # what the UI shows as the run's duration
            # from the run's creation (a click on Launch in the UI, a sensor's request) to its end: the queue, the
            # daemon's dequeue, the worker's spawn and imports, the run
            "queued_to_end_s": record.end_time - record.create_timestamp.timestamp(),
            "launch_to_end_s": record.end_time - launched,  # also the `dagster job launch` command's own start
            "worker_cpu_s": sum(cpu.values()),
            "processes": len(cpu),
            "largest_peak_gb": max(peak.values()) / 1e6,  # the run worker's (in_process) or the largest step's
            "sum_of_peaks_gb": sum(peak.values()) / 1e6,
            "load": load(),
        }
    finally:
        os.killpg(daemon.pid, 15)
        daemon.wait(timeout=60)


def open_instance_at(home: Path):
    import dagster as dg
    from dagster._core.instance.ref import InstanceRef

    return dg.DagsterInstance.from_ref(InstanceRef.from_dir(str(home)))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", default="/tmp/daemon-bench")
    parser.add_argument("--date", default="2018-07-24")
    parser.add_argument("--preset", default="test")
    parser.add_argument("--points", type=int, default=None, help="points per epoch (default: the preset's)")
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--executors", default="in_process,multiprocess")
    args = parser.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    project_dir = work / "project"
    if not (project_dir / "project.toml").is_file():
        from progress_pipeline.simulate import generate_demo_project

        generate_demo_project(
            project_dir,
            preset=args.preset,
            dates=[args.date],
            points_per_epoch=args.points,
            overwrite=True,
            name="daemon-bench",
        )
    lake = Lake(work / "lake")
    os.environ.pop("DAGSTER_HOME", None)
    project = register_project_folder(project_dir, lake)
    from progress_pipeline.orchestration.runner import materialize_project

    with open_instance(lake.root) as instance:  # the project inputs, and a first date (warms the file cache)
        materialize_project(lake, project, instance, report=True)
    rows = []
    for _ in range(args.repeat):
        rows.append({"how": "in-process, warm process", **in_process(lake, project, args.date)})
        rows.append({"how": "in-process, fresh process (CLI)", **in_process_cold(lake, project, args.date)})
        rows.append({"how": "a run worker's start (imports, definitions)", **worker_start(lake, project)})
        for executor in filter(None, args.executors.split(",")):
            rows.append(
                {"how": f"daemon, {executor} executor", **through_daemon(work, lake, project, args.date, executor)}
            )
    for row in rows:
        print(json.dumps({k: round(v, 2) if isinstance(v, float) else v for k, v in row.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
