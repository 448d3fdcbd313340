"""Command line: ``progress-pipeline run PROJECT_DIR``, ``demo``, ``backfill``, ``ui``, ``report``, ``verify``,
``withdraw``.

Errors in the input end the run with one line on stderr naming the file and the problem, exit status 2;
warnings (accepted, but worth a look) are lines starting ``progress-pipeline: warning:``.
"""

from __future__ import annotations

import argparse
import atexit
import gc
import os
import sys
import time
from pathlib import Path

from ..errors import PipelineError
from ..report.text import result_text

EXPORT_POC_COLUMNS = ["element", "scan_date", "poc", "poc_raw", "planned_poc", "difference", "detected"]
EXPORT_REGISTRATION_COLUMNS = ["scan_date", "points_in", "points_matched", "rmse_m"]


def _lake_root(args) -> Path:
    """``--lake``, else ``$PROGRESS_PIPELINE_LAKE``, else ``./data_lake``."""
    from ..io.lake import default_lake_root

    return default_lake_root(args.lake)


def _dates(args) -> list[str] | None:
    """``--dates a,b`` as a list (None when not given)."""
    return [d.strip() for d in args.dates.split(",") if d.strip()] if args.dates else None


def export(result, directory: Path, project=None) -> None:
    from ..io.tables import write_csv_atomic

    directory.mkdir(parents=True, exist_ok=True)
    poc = result.poc.copy()
    poc["detected"] = poc["detected"].map({True: "true", False: "false"})
    global_ids = {e.name: e.global_id for e in project.elements if e.global_id} if project is not None else {}
    if global_ids:  # an IFC design: each element's GlobalId right after the contract columns
        poc.insert(len(EXPORT_POC_COLUMNS), "global_id", poc["element"].map(global_ids))
    write_csv_atomic(poc, directory / "poc.csv")
    registration = result.registration
    write_csv_atomic(
        registration[
            EXPORT_REGISTRATION_COLUMNS + [c for c in registration.columns if c not in EXPORT_REGISTRATION_COLUMNS]
        ],
        directory / "registration.csv",
    )


def print_inputs(project, out=None) -> None:
    """On stderr: where an IFC design was placed, and one line per input that could not be used."""
    out = out or sys.stderr
    if project.design_source is not None and project.design_source.kind == "ifc":
        print(f"progress-pipeline: {project.design_source.describe()}", file=out)
    for line in project.warnings:
        print(f"progress-pipeline: warning: {line}", file=out)


def print_result(result, out=sys.stdout) -> None:
    print(result_text(result.poc, result.registration), file=out)


def cmd_run(args) -> int:
    """Register the folder in the lake's landing area, materialize its Dagster assets in-process for every
    scan date, print (and export) the tables read back from the lake: the same lake contents as the UI's."""
    from ..io.lake import Lake
    from ..io.project import load_project
    from ..orchestration.runner import run_in_lake
    from .progress import DateProgress

    lake = _lake_root(args)
    project = load_project(Path(args.project_dir))  # input errors surface here, before anything lands
    print_inputs(project)
    report = not args.no_report
    with DateProgress(len(project.epochs)) as bar:  # silent unless stderr is a terminal
        result = run_in_lake(
            Path(args.project_dir),
            lake,
            method=args.method,
            on_date=bar,
            report=report,
            reuse=not args.recompute,
            project=project,
        )
    print_result(result)
    if args.export:
        export(result, Path(args.export), project)
        export_owner_files(project.config.name, Path(args.export), Lake(lake))
        if report:
            export_report(project.config.name, Path(args.export), Lake(lake))
        print(f"\nexported to {args.export}", file=sys.stderr)
    print_where(project.config.name, Lake(lake), report=report)
    return 0


def command_name() -> str:
    """How to call this command again: ``progress-pipeline`` when that is on PATH, else its path."""
    import shutil

    mine = Path(sys.executable).with_name("progress-pipeline")
    found = shutil.which("progress-pipeline")
    if found and Path(found).resolve() == mine.resolve():
        return "progress-pipeline"
    try:
        return str(mine.relative_to(Path.cwd()))
    except ValueError:
        return str(mine)


def print_where(project: str, lake, report: bool = True, out=None) -> None:
    """Where the run's report and Dagster runs are, and the one command that opens the UI on them."""
    from ..io.lake import default_lake_root
    from ..orchestration.instance import instance_home
    from ..report import REPORT_DIR

    out = out or sys.stderr
    me = command_name()
    default = default_lake_root()
    default = default if isinstance(default, str) else default.absolute()
    lake_arg = "" if str(lake.location) == str(default) else f" --lake {lake.location}"
    index = lake.report_dir(project) / REPORT_DIR / "index.html"
    if report and index.is_file():
        print(f"report:    {index.absolute()}  (open it: {me} report {project}{lake_arg})", file=out)
    print(f"Dagster:   {me} ui{lake_arg}  (the UI on these runs; instance {instance_home(lake.root)})", file=out)


def export_report(project_name: str, directory: Path, lake) -> int:
    """The report the run rendered in the lake (pages, pictures, labelled LAZ clouds, status meshes) into
    DIR/report/: cloned (copy-on-write where the file system allows), never rendered twice."""
    from ..io._links import clone_tree
    from ..report import REPORT_DIR

    with lake.report_folder(project_name) as folder:  # from S3: the cache's copy, pulled first
        return clone_tree(folder / REPORT_DIR, Path(directory) / REPORT_DIR)


def export_owner_files(project_name: str, directory: Path, lake) -> int:
    """progress.ifc, issues.bcf and schedule_update.csv, as the run wrote them in the lake, into DIR/."""
    from ..io._links import clone
    from ..orchestration.assets import OWNER_EXPORTS_DIR

    with lake.report_folder(project_name) as reports:  # from S3: the cache's copy, pulled first
        folder = reports / OWNER_EXPORTS_DIR
        files = sorted(folder.iterdir()) if folder.is_dir() else []
        for path in files:
            clone(path, Path(directory) / path.name)
    return len(files)


def cmd_backfill(args) -> int:
    """Replay a project's scan dates into the Dagster instance the UI shows: in this process, one run of
    ``<project>_scan_dates_job`` per date (tagged ``progress_pipeline/backfill``); with ``--daemon`` as a
    Dagster backfill the daemon runs (the UI's Backfills tab); with ``--submit`` as one for the daemon's
    workers, up to K dates at once (``--parallel``)."""
    import uuid

    from ..errors import InputError
    from ..io.lake import Lake
    from ..orchestration.instance import instance_home, open_instance
    from ..orchestration.runner import materialize_project, register_project_folder, submit_backfill

    lake = Lake(_lake_root(args))
    target = Path(args.project)
    if (target / "project.toml").is_file():
        name = register_project_folder(target, lake, args.method)
    else:
        name = args.project
        if name not in lake.landing_projects():
            raise InputError(
                lake.landing_dir(name),
                "no such project in the lake's landing area (give a project folder to register it)",
            )
    dates = _dates(args)
    if args.submit:
        return submit_parallel_backfill(args, lake, name, dates)
    if args.parallel or args.wait or args.no_report:
        raise InputError("--parallel/--wait/--no-report", "only with --submit (the daemon runs dates in parallel)")
    if args.daemon:
        with open_instance(lake.root) as instance:
            backfill_id, count = submit_backfill(lake, name, instance, dates=dates, method=args.method)
        print(
            f"backfill {backfill_id} of {name}: {count} scan dates submitted to the daemon of {instance_home(lake.root)}"
            f"; follow it in the UI's Backfills tab (progress-pipeline ui --lake {lake.location})"
        )
        return 0
    backfill_id = uuid.uuid4().hex[:8]
    from ..io.locks import holding
    from .progress import DateProgress

    with (
        holding(lake.lock(name)),
        open_instance(lake.root) as instance,
        DateProgress(len(dates) if dates else 0) as bar,
    ):
        out = materialize_project(
            lake,
            name,
            instance,
            method=args.method,
            dates=dates,
            on_date=bar,
            tags={"progress_pipeline/backfill": backfill_id, "progress_pipeline/project": name},
        )
    print(f"backfill {backfill_id} of {name}: {len(out.outcomes)} scan dates")
    for o in out.outcomes:
        print(f"  {o.date}  {'ok' if o.ok else 'FAILED'}  run {o.run_id}" + ("" if o.ok else f"  {o.error}"))
    print(f"  roll-ups  {'ok' if not out.rollup_error else 'FAILED  ' + out.rollup_error}")
    if out.failed or out.rollup_error:
        first = out.failed[0] if out.failed else None
        reason = f"{first.date}: {first.error}" if first else out.rollup_error
        print(
            f"progress-pipeline: {len(out.failed)} of {len(out.outcomes)} scan dates failed; first {reason}",
            file=sys.stderr,
        )
        return 2
    return 0


def submit_parallel_backfill(args, lake, name: str, dates: list[str] | None) -> int:
    """``backfill --submit``: the dates as one Dagster asset backfill for the daemon (inputs, dates, roll-ups), at
    most K dates at once (``--parallel K``, else the instance's setting, else from the memory a date needs)."""

    from ..errors import InputError
    from ..io.scans import point_count
    from ..orchestration import backfills
    from ..orchestration.assets import project_assets
    from ..orchestration.definitions import build_definitions
    from ..orchestration.instance import open_instance

    if args.method:
        raise InputError("--method", "not with --submit: the daemon's runs use project.toml's method")
    epochs = {e.key: e for e in lake.epochs(name, fetch=False)}
    dates = dates or sorted(epochs)
    unknown = [d for d in dates if d not in epochs]
    if unknown:
        raise InputError(lake.scans_dir(name), f"no scan files for {', '.join(unknown)}")
    pa = project_assets(name)
    graph = build_definitions(lake.location).resolve_asset_graph()
    with open_instance(lake.root) as instance:
        k, how = args.parallel, "--parallel"
        if k is None and (k := backfills.parallel_dates(instance)) is not None:
            how = "this instance's setting"
        if k is None:
            sizes = {rel: st.size for rel, st in lake.scan_files(name).items()}
            largest = max(dates, key=lambda d: sum(sizes.get(f.name, 0) for f in epochs[d].files))  # by bytes
            points = sum(point_count(lake.storage.fetch(lake.relpath(f))) for f in epochs[largest].files)
            k = backfills.default_parallel_dates(points, available_memory(), os.cpu_count() or 1)
            how = (
                f"{points / 1e6:.1f} M points per date, {backfills.date_run_bytes(points) / 2**30:.1f} GB per date run"
            )
        backfills.set_parallel_dates(instance, k)
        backfill_id = backfills.submit_backfill(
            instance, graph, pa, dates, tags={"progress_pipeline/project": name}, report=not args.no_report
        )
        print(f"backfill {backfill_id} of {name}: {len(dates)} scan dates for the daemon, {k} at once ({how})")
        if not args.wait:
            return 0
        out = backfills.wait_for_backfill(instance, backfill_id, dates)
    for date, status in out.dates.items():
        print(f"  {date}  {'ok' if status == 'SUCCESS' else status}")
    print(f"  roll-ups  {'ok' if out.rollups == 'SUCCESS' else out.rollups}")
    if out.failed or out.rollups != "SUCCESS":
        print(
            f"progress-pipeline: backfill {backfill_id} {out.status}: {len(out.failed)} of {len(dates)} scan dates "
            "did not succeed (their runs' logs are in the UI)",
            file=sys.stderr,
        )
        return 2
    return 0


def ui_command(
    lake_root: Path, host: str = "127.0.0.1", port: int = 3000, report_port: int | None = None
) -> tuple[list[str], dict, Path]:
    """``dagster dev`` on the lake's instance: (argv, environment, working directory). It runs from the
    instance folder, whose dagster.yaml is then the one in force (no warning about another one); the runs it
    launches link their pictures and report to the report server on ``report_port`` (default ``port + 1``)."""
    from ..io.lake import LAKE_ENV
    from ..orchestration.assets import REPORT_URL_ENV
    from ..orchestration.instance import HOME_ENV, instance_home, prepare_home

    lake = Path(lake_root).absolute()
    home = prepare_home(instance_home(lake))
    dagster = Path(sys.executable).with_name("dagster")
    argv = [str(dagster), "dev", "-h", host, "-p", str(port), "-w", str(home / "workspace.yaml")]
    env = {**os.environ, LAKE_ENV: str(lake), HOME_ENV: str(home)}
    env[REPORT_URL_ENV] = f"http://{host}:{report_port or port + 1}"
    return argv, env, home


def serve_reports(lake_root: Path, host: str, port: int):
    """``<lake>/reports/`` read-only over HTTP on ``host:port`` (a thread): the pictures the UI shows in place
    and the HTML report its links open. Returns the server (``shutdown()`` stops it)."""
    import functools
    import threading
    from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer

    from ..io.lake import Lake

    root = Lake(Path(lake_root)).root.absolute() / "reports"
    root.mkdir(parents=True, exist_ok=True)

    class Handler(SimpleHTTPRequestHandler):
        def log_message(self, *args):  # the UI's own log is enough
            pass

    server = ThreadingHTTPServer((host, port), functools.partial(Handler, directory=str(root)))
    threading.Thread(target=server.serve_forever, daemon=True, name="reports").start()
    return server


def cmd_ui(args) -> int:
    """The Dagster UI (webserver and daemon) on the lake and its instance, and its report server, on loopback."""
    import signal
    import subprocess

    report_port = args.report_port or args.port + 1
    argv, env, home = ui_command(_lake_root(args), args.host, args.port, report_port)
    if args.print_command:
        lake = env["PROGRESS_PIPELINE_LAKE"]
        print(f"cd {home} && DAGSTER_HOME={home} PROGRESS_PIPELINE_LAKE={lake} {' '.join(argv)}")
        return 0
    reports = serve_reports(Path(env["PROGRESS_PIPELINE_LAKE"]), args.host, report_port)
    print(
        f"Dagster UI: http://{args.host}:{args.port}   reports: http://{args.host}:{report_port}   "
        f"(lake {env['PROGRESS_PIPELINE_LAKE']}, instance {home}); Ctrl-C stops both",
        file=sys.stderr,
    )
    proc = subprocess.Popen(argv, cwd=home, env=env)
    try:
        return proc.wait()
    except KeyboardInterrupt:
        proc.send_signal(signal.SIGINT)
        return proc.wait()
    finally:
        reports.shutdown()
        reports.server_close()


def cmd_report(args) -> int:
    """Open a project's report (index.html in the lake) in the browser, or print where it is."""
    import webbrowser

    from ..errors import InputError
    from ..io.lake import Lake
    from ..report import REPORT_DIR

    lake = Lake(_lake_root(args))
    index = (lake.report_dir(args.project) / REPORT_DIR / "index.html").absolute()
    if not index.is_file():
        raise InputError(index, "no report yet: run the project first (progress-pipeline run, or the UI)")
    print(index)
    if not args.print_only:
        webbrowser.open(index.as_uri())
    return 0


def cmd_verify(args) -> int:
    """Re-hash the lake's files against their lineage; one line per mismatch, exit 2 if any."""
    from ..io.lake import Lake, check_name

    lake = Lake(_lake_root(args))
    if args.project:
        check_name(args.project)
    mismatches = lake.verify(args.project)
    for m in mismatches:
        print(m)
    scope = f"project {args.project}" if args.project else "every project"
    if mismatches:
        print(f"progress-pipeline: {len(mismatches)} mismatch(es) in lake {lake.location} ({scope})", file=sys.stderr)
        return 2
    print(f"lake {lake.location} ({scope}): every file matches its lineage", file=sys.stderr)
    return 0


def cmd_withdraw(args) -> int:
    """Take a scan (or every pass of a date) out of a project's landing area, recorded in lineage; then
    refresh the project's roll-ups without it."""
    from ..io.lake import Lake, check_name
    from ..orchestration.runner import refresh_rollups

    lake = Lake(_lake_root(args))
    check_name(args.project)
    moved = lake.withdraw(args.project, args.target, reason=args.reason or "")
    for rel in moved:
        print(f"withdrawn: {rel}")
    error = refresh_rollups(lake, args.project)
    if error:
        print(f"progress-pipeline: roll-ups not refreshed: {error}", file=sys.stderr)
        return 2
    return 0


def available_memory() -> int:
    """Bytes of memory available to new processes here (MemAvailable of /proc/meminfo; else free pages)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def cmd_demo(args) -> int:
    from ..io.lake import Lake
    from .evaluation import demo_name, run_demo

    dates = _dates(args)
    rc = run_demo(lake=_lake_root(args), preset=args.preset, method=args.method, dates=dates, design=args.design)
    print()
    print_where(demo_name(args.preset, dates, args.design), Lake(_lake_root(args)), out=sys.stdout)
    return rc


def cmd_evaluate(args) -> int:
    """Both methods on simulated scenarios (or a set of the bridge family) against ground truth; the tables
    of docs/accuracy.md."""
    if args.set:
        return _evaluate_family(args)
    from .evaluation import SCENARIOS, SWEEP_DATES, evaluate, markdown_table

    methods = args.methods.split(",")
    if args.scenarios == "offset-sweep":
        return _evaluate_offset_sweep(args, methods)
    scenarios = list(SCENARIOS) if args.scenarios == "all" else args.scenarios.split(",")
    dates = None if args.all_dates else SWEEP_DATES
    coarse = args.coarse.split(",") if args.coarse else None
    table = evaluate(
        Path(args.work),
        methods,
        scenarios,
        dates,
        preset=args.preset,
        log=lambda line: print(line, file=sys.stderr),
        coarse=coarse,
    )
    print(markdown_table(table))
    return 0


def _evaluate_offset_sweep(args, methods: list[str]) -> int:
    """``evaluate --scenarios offset-sweep``: demo dates with their scan files shifted and turned (issue 14):
    the table of docs/accuracy.md's registration sweep; every case's figures into WORK/offset-sweep.csv."""
    from .offset_sweep import SWEEP_DATES, run_sweep, sweep_cases, sweep_table

    work = Path(args.work) / "offset-sweep"
    started = time.perf_counter()
    rows = run_sweep(
        work,
        methods,
        dates=SWEEP_DATES,
        cases=sweep_cases(negative=args.negative),
        preset=args.preset,
        log=lambda line: print(line, file=sys.stderr),
    )
    rows.to_csv(work / "offset-sweep.csv", index=False)
    print(sweep_table(rows).to_markdown(index=False))
    print(f"({len(rows)} runs in {time.perf_counter() - started:.0f} s; figures in {work / 'offset-sweep.csv'})")
    return 0


def _evaluate_family(args) -> int:
    """``evaluate --set dev|heldout``: every bridge of the set, generated once (cached by seed and generator
    version under --work), scored with each method; the markdown tables on stdout, and beside the bridges
    FAMILY-SET-cells.csv (every cell, for a closer look) and FAMILY-SET.md. The files are rewritten after each
    bridge, so a run stopped part-way leaves the tables of the bridges it finished (the heading says how many)."""
    import resource
    import time

    import pandas as pd

    from ..io._atomic import atomic_output
    from ..io.tables import write_csv_atomic
    from ..simulate.family import SETS
    from .evaluation import evaluate_family, family_markdown, family_tables

    work = Path(args.work)
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else list(SETS[args.set])
    started = time.perf_counter()
    all_cells, all_bridges, text = [], [], ""
    for done, seed in enumerate(seeds, start=1):
        cells, bridges = evaluate_family(
            work,
            args.set,
            args.methods.split(","),
            seeds=[seed],
            log=lambda line: print(line, file=sys.stderr),
            coarse=args.coarse,
            points_per_epoch=args.points,
        )
        all_cells.append(cells)
        all_bridges.append(bridges)
        cells, bridges = pd.concat(all_cells, ignore_index=True), pd.concat(all_bridges, ignore_index=True)
        text = family_markdown(args.set, family_tables(cells, bridges), bridges)
        if done < len(seeds):
            text += f"\n(Part-way: {done} of the {len(seeds)} bridges asked for scored so far.)\n"
        usage = resource.getrusage(resource.RUSAGE_SELF)
        text += (
            f"\nWall time (generation included): {(time.perf_counter() - started) / 60:.1f} min; CPU time of the "
            f"run (user + system, all threads): {(usage.ru_utime + usage.ru_stime) / 60:.1f} min.\n"
        )
        write_csv_atomic(cells, work / f"family-{args.set}-cells.csv")
        write_csv_atomic(bridges, work / f"family-{args.set}-bridges.csv")
        with atomic_output(work / f"family-{args.set}.md") as f:
            f.write(text.encode("utf-8"))
    print(text)
    return 0


def cmd_bench(args) -> int:
    """The speed benchmark of issue 6 (progress_pipeline/bench.py; docs/performance.md)."""
    from .bench import main as bench_main

    return bench_main(args.bench_args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="progress-pipeline", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="compute POC tables for a project folder")
    run.add_argument("project_dir")
    run.add_argument("--lake", help="data lake folder (default $PROGRESS_PIPELINE_LAKE or ./data_lake)")
    run.add_argument(
        "--export",
        help="write poc.csv and registration.csv here (and progress.ifc, issues.bcf, schedule_update.csv for an IFC design or a task schedule)",
    )
    run.add_argument("--method", help="coverage (the default) or spr811 (the report's method)")
    run.add_argument(
        "--no-report", action="store_true", help="with --export: only the CSV tables, no pictures/HTML/clouds"
    )
    run.add_argument(
        "--recompute",
        action="store_true",
        help="compute the inputs, every date and the roll-ups again (default: keep what is unchanged)",
    )
    run.set_defaults(func=cmd_run)
    backfill = sub.add_parser(
        "backfill", help="replay a project's scan dates into the Dagster instance the UI shows (one run per date)"
    )
    backfill.add_argument(
        "project", help="a project name in the lake's landing area, or a project folder (registered first)"
    )
    backfill.add_argument("--lake", help="data lake folder (default $PROGRESS_PIPELINE_LAKE or ./data_lake)")
    backfill.add_argument("--dates", help="comma-separated scan dates (default: every date in landing)")
    backfill.add_argument("--method", help="method for this backfill (default: project.toml's)")
    backfill.add_argument(
        "--submit",
        action="store_true",
        help="hand the dates to the Dagster daemon as one backfill (inputs, dates, roll-ups) instead of running them here",
    )
    backfill.add_argument(
        "--parallel",
        type=int,
        metavar="K",
        help="with --submit: at most K dates at once on the workers (default: the instance's setting, else from the "
        "memory a date run needs and this machine's memory and cores)",
    )
    backfill.add_argument(
        "--wait", action="store_true", help="with --submit: wait for the backfill and report each date"
    )
    backfill.add_argument(
        "--no-report", action="store_true", help="with --submit: leave out the report's assets (labelled clouds, pages)"
    )
    backfill.add_argument(
        "--daemon",
        action="store_true",
        help="submit a Dagster backfill for the daemon to run (Backfills tab) instead of running here",
    )
    backfill.set_defaults(func=cmd_backfill)
    ui = sub.add_parser("ui", help="the Dagster UI on the lake and the instance the command line records into")
    ui.add_argument("--lake", help="data lake folder (default $PROGRESS_PIPELINE_LAKE or ./data_lake)")
    ui.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    ui.add_argument("--port", type=int, default=3000)
    ui.add_argument("--report-port", type=int, help="port of the report server (default: --port + 1)")
    ui.add_argument("--print-command", action="store_true", help="print the dagster dev command instead")
    ui.set_defaults(func=cmd_ui)
    report = sub.add_parser("report", help="open a project's report (index.html) in the browser")
    report.add_argument("project", help="project name in the lake")
    report.add_argument("--lake", help="data lake folder (default $PROGRESS_PIPELINE_LAKE or ./data_lake)")
    report.add_argument("--print-only", action="store_true", help="print the path, open nothing")
    report.set_defaults(func=cmd_report)
    verify = sub.add_parser(
        "verify", help="re-hash the lake's files against their lineage: one line per mismatch, exit 2 if any"
    )
    verify.add_argument("project", nargs="?", help="one project of the lake (default: every project)")
    verify.add_argument("--lake", help="data lake folder (default $PROGRESS_PIPELINE_LAKE or ./data_lake)")
    verify.set_defaults(func=cmd_verify)
    withdraw = sub.add_parser(
        "withdraw",
        help="take a bad scan (a file, or every pass of a date) out of a project's landing area, recorded in lineage",
    )
    withdraw.add_argument("project", help="project name in the lake")
    withdraw.add_argument("target", help="a scan file name in landing/<project>/scans/, or a scan date YYYY-MM-DD")
    withdraw.add_argument("--lake", help="data lake folder (default $PROGRESS_PIPELINE_LAKE or ./data_lake)")
    withdraw.add_argument("--reason", help="why (recorded in lineage)")
    withdraw.set_defaults(func=cmd_withdraw)
    demo = sub.add_parser("demo", help="generate the built-in Truax Creek demo, run it, compare with ground truth")
    demo.add_argument("--lake", help="data lake folder (default $PROGRESS_PIPELINE_LAKE or ./data_lake)")
    demo.add_argument("--preset", default="test", help="scan density preset: test (~0.5 M points/epoch) or report")
    demo.add_argument("--method", help="coverage (the default) or spr811 (the report's method)")
    demo.add_argument("--dates", help="comma-separated subset of the nine scan dates (a quicker look)")
    demo.add_argument(
        "--design",
        default="stl",
        choices=("stl", "ifc"),
        help="stl: STL meshes + CSVs (default); ifc: the bridge as one IFC 4.3 model with its work schedule",
    )
    demo.set_defaults(func=cmd_demo)
    ev = sub.add_parser("evaluate", help="score both methods against the simulator's ground truth (docs/accuracy.md)")
    ev.add_argument(
        "--work", default="data_lake/evaluate", help="folder for the generated scenarios (reused if present)"
    )
    ev.add_argument("--methods", default="coverage,spr811")
    ev.add_argument(
        "--scenarios",
        default="demo",
        help="comma-separated, or 'all': demo, noise-1cm, noise-6cm, passes-1, passes-3, drift-2x, long-skewed, bearing-250; "
        "or offset-sweep alone: demo dates with their scan files shifted and turned (issue 14)",
    )
    ev.add_argument("--negative", action="store_true", help="with offset-sweep: every shift and heading both ways")
    ev.add_argument(
        "--set",
        choices=["dev", "heldout"],
        help="score a set of the bridge family instead (issue 13): dev to tune on, heldout only ever to be scored",
    )
    ev.add_argument("--seeds", help="with --set: only these seeds of it (comma-separated)")
    ev.add_argument(
        "--points", type=int, help="with --set: points per epoch instead of the generator's (a quicker, coarser look)"
    )
    ev.add_argument("--all-dates", action="store_true", help="all nine dates (default: five representative dates)")
    ev.add_argument("--preset", default="test")
    ev.add_argument(
        "--coarse",
        help="comma-separated coarse registration modes to run each with, e.g. control-points,auto (auto rows then say how far they land from the control-point run); with --set one mode for every bridge",
    )
    ev.set_defaults(func=cmd_evaluate)
    bench = sub.add_parser(
        "bench",
        add_help=False,
        prefix_chars="\x00",
        help="speed benchmark: stage x size table (bench --help; docs/performance.md)",
    )
    bench.add_argument("bench_args", nargs=argparse.REMAINDER)
    bench.set_defaults(func=cmd_bench)
    return parser


GC_THRESHOLD = 10_000  # objects allocated between young-generation collections (default 700)


def main(argv: list[str] | None = None) -> int:
    # At exit the interpreter collects every object still tracked (~0.4 M after a run: Dagster's, pandas',
    # matplotlib's; ~1 s); frozen, they are freed with the process instead, unexamined.
    atexit.register(gc.freeze)
    # A run allocates millions of small containers (Dagster's events, pandas', matplotlib's): at the default
    # first threshold (700) the cyclic collector ran ~1,240 times in a 6 M-point `run --export`, 1.45 s in all,
    # holding the lock; at 10,000, ~90 times, ~0.75 s (measured with gc.callbacks). Restored on return (tests
    # call ``main``).
    thresholds = gc.get_threshold()
    gc.set_threshold(GC_THRESHOLD, *thresholds[1:])
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except PipelineError as err:
        print(f"progress-pipeline: {err}", file=sys.stderr)
        return 2
    finally:
        gc.set_threshold(*thresholds)


if __name__ == "__main__":
    sys.exit(main())
