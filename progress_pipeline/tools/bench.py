"""Speed benchmark (issue 6): one scan epoch from files to raw POC, stage by stage, at several sizes.

    progress-pipeline bench [--sizes 1,3,6,12] [--workdir DIR] [--markdown FILE] [--json FILE]
    .venv/bin/python benchmarks/run_benchmarks.py ...        (the same)

Workloads are built with the demo simulator (Truax Creek, 12 elements, scan date 2018-08-22: two passes,
one .las and one .laz) at N million points per epoch and cached in the work directory. Every measurement
runs in a fresh subprocess, so its peak memory (ru_maxrss, plus a 2 ms sampler of the resident set for the
per-stage peak) is its own. Printed: stage x size for the default method and for spr811, the decode-only
time of the same files (laspy + lazrs, nothing else) beside the ingest stage, a comparison at one size
(ours vs a straightforward open3d full-resolution point-to-point ICP), and the roll-up over 20 dates x 12
elements. Not a test: numbers depend on the machine (docs/performance.md has ours).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import resource
import subprocess
import sys
import threading
import time
from pathlib import Path

DATE = "2018-08-22"  # two passes that day (one LAS, one LAZ)
DEFAULT_SIZES = (1, 3, 6, 12)  # million points per epoch
COMPARE_SIZE = 6
O3D_MAX_ITERATIONS = 30
STAGES = ("load_project", "virtual_cloud", "ingest", "register", "segment", "measure")
EPOCH_STAGES = ("ingest", "register", "segment", "measure")  # "from files to raw POC"


# ------------------------------------------------------------------------------------------- measuring


class PeakSampler:
    """Resident-set high-water mark per stage: a thread samples /proc/self/statm every ``interval`` s
    (numpy releases the GIL in its heavy loops, so samples keep coming); ru_maxrss gives the exact
    process peak so far."""

    def __init__(self, interval: float = 0.002):
        self.interval = interval
        self.page = os.sysconf("SC_PAGE_SIZE")
        self.peak = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def rss(self) -> int:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * self.page

    def _run(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, self.rss())
            time.sleep(self.interval)

    def reset(self) -> None:
        self.peak = self.rss()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def _maxrss() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # kB on Linux


class StageTimer:
    def __init__(self):
        self.sampler = PeakSampler()
        self.stages: dict[str, dict] = {}

    def __call__(self, name, fn, *args, **kwargs):
        self.sampler.reset()
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn(*args, **kwargs)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        self.sampler.peak = max(self.sampler.peak, self.sampler.rss())
        self.stages[name] = {"wall_s": wall, "cpu_s": cpu, "peak_rss": self.sampler.peak, "maxrss_so_far": _maxrss()}
        return out


# ------------------------------------------------------------------------------------------- children


def _project(path: str):
    from ..io.project import load_project

    return load_project(Path(path))


def child_method(spec: dict) -> dict:
    """One epoch, one method, stage by stage (the stage functions the assets call, without the lake)."""
    from .. import stages as P
    from ..method import build_method

    timer = StageTimer()
    project = timer("load_project", _project, spec["project"])
    config = project.config.model_copy(update={"method": spec["method"]})
    virtual = timer("virtual_cloud", P.virtual_cloud, project.elements, config)
    coarse = P.coarse_registration(
        config, project.control_points, project.epochs, project.scan_origin, virtual, project.root / "scans"
    )
    method = build_method(config)
    epoch = project.epochs[0]
    box = P.scan_box(virtual, coarse)
    scan = timer("ingest", P.ingest, epoch, config, project.scan_origin, box)
    reg = timer("register", P.register, method, virtual, scan, coarse)
    seg = timer("segment", P.segment, method, virtual, reg, scan)
    raw = timer("measure", P.measure, method, virtual, reg, seg, scan, project.elements)
    timer.sampler.stop()
    return {
        "stages": timer.stages,
        "maxrss": _maxrss(),
        "points_read": scan.points_read,
        "points_cropped": len(scan.points),
        "virtual_points": len(virtual.points),
        "files": [p.name for p in epoch.files],
        "rmse_m": reg.rmse,
        "points_matched": reg.points_matched,
        "icp_iterations": reg.iterations,
        "poc_raw": {e: (None if v != v else v) for e, v in zip(raw["element"], raw["poc_raw"])},
    }


def child_decode(spec: dict) -> dict:
    """Decode-only: laspy reading every pass (LAZ through lazrs, parallel), all point fields, nothing else;
    then our reader of the same files (decode + scale to float64 metres at the local origin)."""
    import laspy

    from ..io.scans import _LAZ_BACKEND, read_epoch

    project = _project(spec["project"])
    epoch = project.epochs[0]
    files = {}
    t_all = time.perf_counter()
    for path in epoch.files:
        t0 = time.perf_counter()
        with laspy.open(path, laz_backend=_LAZ_BACKEND) as reader:
            points = reader.read_points(reader.header.point_count)
        files[path.name] = {"seconds": time.perf_counter() - t0, "points": len(points)}
        del points
    decode = time.perf_counter() - t_all
    t0 = time.perf_counter()
    xyz = read_epoch(epoch, project.config.unit_scale, project.scan_origin)
    ours = time.perf_counter() - t0
    return {
        "decode_s": decode,
        "files": files,
        "read_epoch_s": ours,
        "points": len(xyz),
        "backend": str(_LAZ_BACKEND),
        "maxrss": _maxrss(),
    }


def child_open3d(spec: dict) -> dict:
    """The straightforward way: laspy -> numpy -> open3d clouds of the full scan and the full virtual cloud,
    open3d point-to-point ICP at full resolution (7 cm, relative fitness / RMSE 1e-6, capped iterations),
    from the coarse transform. Registration only (open3d has no POC); the virtual cloud is ours, timed apart."""
    import laspy
    import numpy as np
    import open3d as o3d

    from .. import stages as P
    from ..io.scans import _LAZ_BACKEND

    timer = StageTimer()
    project = timer("load_project", _project, spec["project"])
    virtual = timer("virtual_cloud", P.virtual_cloud, project.elements, project.config)
    coarse = P.coarse_registration(
        project.config, project.control_points, project.epochs, project.scan_origin, virtual, project.root / "scans"
    )

    def read():
        parts = []
        for path in project.epochs[0].files:
            las = laspy.read(path, laz_backend=_LAZ_BACKEND)
            parts.append(np.column_stack([las.x, las.y, las.z]) * project.config.unit_scale - project.scan_origin)
        return np.concatenate(parts)

    scan = timer("read_scan", read)

    def clouds():
        target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scan))
        source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(virtual.points))
        return source, target

    source, target = timer("build_clouds", clouds)
    criteria = o3d.pipelines.registration.ICPConvergenceCriteria(
        relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=spec["max_iterations"]
    )
    result = timer(
        "icp",
        o3d.pipelines.registration.registration_icp,
        source,
        target,
        0.07,
        coarse.transform,
        o3d.pipelines.registration.TransformationEstimationPointToPoint(),
        criteria,
    )
    timer.sampler.stop()
    return {
        "stages": timer.stages,
        "maxrss": _maxrss(),
        "points": len(scan),
        "virtual_points": len(virtual.points),
        "fitness": result.fitness,
        "rmse_m": result.inlier_rmse,
        "correspondences": len(result.correspondence_set),
        "max_iterations": spec["max_iterations"],
    }


def child_rollup(spec: dict) -> dict:
    """The roll-up (rules across dates + planned POC and differences) over ``dates`` dates x the project's
    elements: what a new date recomputes besides its own partition."""
    import numpy as np
    import pandas as pd

    from .. import stages as P

    project = _project(spec["project"])
    names = project.element_names
    rng = np.random.default_rng(6)
    start = dt.date(2018, 6, 1)
    rows = []
    for d in range(spec["dates"]):
        date = (start + dt.timedelta(days=7 * d)).isoformat()
        for e in names:
            detected = bool(rng.random() > 0.1)
            rows.append(
                {
                    "element": e,
                    "scan_date": date,
                    "poc_raw": float(rng.integers(0, 101)) if detected else np.nan,
                    "detected": detected,
                    "status": "",
                }
            )
    raw = pd.DataFrame(rows)
    times = []
    for _ in range(spec["repeat"]):
        t0 = time.perf_counter()
        out = P.roll_up(raw, names, project.precedence, project.schedule, project.config, project.elements)
        times.append(time.perf_counter() - t0)
    return {
        "dates": spec["dates"],
        "elements": len(names),
        "rows": len(out),
        "seconds_median": float(np.median(times)),
        "seconds_min": float(min(times)),
        "maxrss": _maxrss(),
    }


def child_dagster(spec: dict) -> dict:
    """Through the Dagster assets (orchestration/runner.py, ephemeral instance, a scratch lake): every date of
    a small demo materialized, then timed: one date partition again (what a new upload runs), and the
    roll-up assets alone (poc_table; then all three, the report pages included)."""
    import tempfile

    import dagster as dg

    from ..io.lake import Lake
    from ..orchestration.assets import project_assets
    from ..orchestration.runner import QUIET, materialize_project, register_project_folder, run_resources
    from ..simulate.demo import generate_demo_project

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = generate_demo_project(
            Path(tmp) / "demo", preset="test", points_per_epoch=spec["points"], overwrite=True
        )
        lake = Lake(Path(tmp) / "lake")
        name = register_project_folder(folder, lake)
        instance = dg.DagsterInstance.ephemeral()
        try:
            t0 = time.perf_counter()
            run = materialize_project(lake, name, instance)
            out["all_dates_s"] = time.perf_counter() - t0
            out["dates"] = len(run.outcomes)
            pa = project_assets(name)
            resources = run_resources(lake)

            def timed(selection, partition=None):
                t0 = time.perf_counter()
                result = dg.materialize(
                    pa.assets,
                    selection=selection,
                    partition_key=partition,
                    instance=instance,
                    resources=resources,
                    raise_on_error=True,
                    run_config=QUIET,
                )
                assert result.success
                return time.perf_counter() - t0

            last = run.outcomes[-1].date
            out["one_date_partition_s"] = timed(pa.date_keys, last)
            out["poc_table_s"] = timed([pa.key("poc_table")])
            out["all_rollups_s"] = timed(pa.rollup_keys)
            out["rollup_assets"] = [k.path[-1] for k in pa.rollup_keys]
        finally:
            instance.dispose()
    out["maxrss"] = _maxrss()
    return out


def _tree_bytes(path: Path) -> int:
    """Bytes a folder takes on disk (blocks; a hard link's blocks counted once, where the link is first met)."""
    seen, total = set(), 0
    for f in Path(path).rglob("*"):
        st = f.lstat()
        if f.is_file() and (st.st_dev, st.st_ino) not in seen:
            seen.add((st.st_dev, st.st_ino))
            total += st.st_blocks * 512
    return total


def child_whole(spec: dict) -> dict:
    """What a user runs: ``progress-pipeline run PROJECT --lake L --export E`` (optionally ``--no-report``) in a
    subprocess on a fresh lake: its wall and CPU time and peak memory, then what the lake holds beside the
    scans (assets without landing; the landing area counted apart, hard links or not)."""
    import tempfile

    with tempfile.TemporaryDirectory(dir=spec.get("tmp")) as tmp:
        lake, export = Path(tmp) / "lake", Path(tmp) / "export"
        cmd = [sys.executable, "-m", "progress_pipeline.tools.cli", "run", spec["project"], "--lake", str(lake)]
        cmd += ["--export", str(export)] + (["--no-report"] if spec.get("no_report") else [])
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if proc.returncode != 0:
            raise RuntimeError(proc.stderr[-2000:])
        scans = sum(f.stat().st_size for f in (Path(spec["project"]) / "scans").iterdir())
        out = {
            "wall_s": wall,
            "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
            "maxrss": after.ru_maxrss * 1024,
            "scans_bytes": scans,
            "assets_bytes": _tree_bytes(lake / "assets"),
            "reports_bytes": _tree_bytes(lake / "reports") if (lake / "reports").exists() else 0,
            "lineage_bytes": _tree_bytes(lake / "lineage"),
            "landing_new_bytes": _tree_bytes(lake / "landing")
            if os.stat(spec["project"]).st_dev != os.stat(tmp).st_dev
            else 0,
        }
    return out


CHILDREN = {
    "method": child_method,
    "decode": child_decode,
    "open3d": child_open3d,
    "rollup": child_rollup,
    "dagster": child_dagster,
    "whole": child_whole,
}


def run_child(spec: dict, timeout: float = 1800) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "progress_pipeline.tools.bench", "--child", json.dumps(spec)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"benchmark child {spec['kind']} failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------------------------------- workloads


def workload(workdir: Path, millions: float, regenerate: bool = False) -> Path:
    """The demo project at ``millions`` M points for the one date (generated in a subprocess, cached)."""
    n = int(round(millions * 1_000_000))
    dest = workdir / f"truax-{n // 1000}k"
    marker = dest / ".bench-workload.json"
    if marker.exists() and not regenerate:
        return dest
    code = (
        "import sys; from pathlib import Path; from progress_pipeline.simulate.demo import generate_demo_project; "
        f"generate_demo_project(Path({str(dest)!r}), preset='report', dates=[{DATE!r}], points_per_epoch={n}, overwrite=True)"
    )
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True)
    marker.write_text(json.dumps({"points_per_epoch": n, "date": DATE, "generated_s": time.perf_counter() - t0}))
    return dest


# ------------------------------------------------------------------------------------------- report


def machine() -> dict:
    import laspy
    import numpy
    import scipy

    info = {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}
    try:
        with open("/proc/cpuinfo") as f:
            info["cpu"] = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), "?")
        with open("/proc/meminfo") as f:
            info["memory_gib"] = round(int(next(ln for ln in f if ln.startswith("MemTotal")).split()[1]) / 2**20, 1)
    except (OSError, StopIteration):
        pass
    from importlib.metadata import PackageNotFoundError, version

    versions = {"numpy": numpy.__version__, "scipy": scipy.__version__, "laspy": laspy.__version__}
    for dist in ("pykdtree", "lazrs", "open3d", "pandas"):
        try:
            versions[dist] = version(dist)
        except PackageNotFoundError:
            versions[dist] = "missing"
    info["versions"] = versions
    return info


def _key(size: float) -> str:
    return f"{float(size):g}"


def _gb(b: float) -> str:
    return f"{b / 1e9:.2f}"


def format_tables(results: dict) -> str:
    sizes = results["sizes"]

    def head(title):
        return [title, "stage".ljust(34) + "".join(f"{f'{s:g} M':>16}" for s in sizes)]

    out = []
    for method in results["methods"]:
        rows = results["runs"][method]
        lines = head(f"{method}: wall seconds (peak RSS GB during the stage)")

        def row(label, cell):
            lines.append(label.ljust(34) + "".join(f"{cell(rows[_key(s)], s):>16}" for s in sizes))

        row(
            "points read / after crop (M)", lambda r, s: f"{r['points_read'] / 1e6:.1f}/{r['points_cropped'] / 1e6:.2f}"
        )
        row("decode only (laspy+lazrs)", lambda r, s: f"{results['decode'][_key(s)]['decode_s']:.2f}")
        for stage in STAGES:
            label = {"virtual_cloud": "virtual cloud (per project)", "load_project": "load project (meshes, csv)"}.get(
                stage, stage
            )
            row(label, lambda r, s, st=stage: f"{r['stages'][st]['wall_s']:.2f} ({_gb(r['stages'][st]['peak_rss'])})")

        def total(r):
            return sum(r["stages"][st]["wall_s"] for st in EPOCH_STAGES)

        row("epoch: files -> raw POC", lambda r, s: f"{total(r):.2f}")
        row(
            "  CPU seconds (2 cores: up to 2x)",
            lambda r, s: f"{sum(r['stages'][st]['cpu_s'] for st in EPOCH_STAGES):.2f}",
        )
        row("  per M points read", lambda r, s: f"{total(r) / (r['points_read'] / 1e6):.2f}")
        row("process peak RSS (GB)", lambda r, s: _gb(r["maxrss"]))
        row("ICP iterations / RMSE (mm)", lambda r, s: f"{r['icp_iterations']}/{r['rmse_m'] * 1000:.1f}")
        out.append("\n".join(lines))
    if results.get("compare"):
        c = results["compare"]
        size = c["size"]
        lines = [
            f"comparison at {size:g} M points (same run; seconds; virtual cloud excluded, built once per project)",
            f"{'':34}{'ingest/read':>12}{'register':>10}{'segment':>9}{'measure':>9}{'total':>9}{'peak GB':>9}{'RMSE mm':>9}",
        ]
        for method in results["methods"]:
            r = results["runs"][method][_key(size)]
            st = r["stages"]
            lines.append(
                f"{'ours, ' + method:34}{st['ingest']['wall_s']:>12.2f}{st['register']['wall_s']:>10.2f}{st['segment']['wall_s']:>9.2f}"
                f"{st['measure']['wall_s']:>9.2f}{sum(st[s]['wall_s'] for s in EPOCH_STAGES):>9.2f}{_gb(r['maxrss']):>9}{r['rmse_m'] * 1000:>9.1f}"
            )
        o = c.get("open3d")
        if o:
            st = o["stages"]
            reg = st["build_clouds"]["wall_s"] + st["icp"]["wall_s"]
            lines.append(
                f"{'open3d p2p ICP, full res (' + str(o['max_iterations']) + ' it)':34}{st['read_scan']['wall_s']:>12.2f}{reg:>10.2f}{'-':>9}{'-':>9}"
                f"{st['read_scan']['wall_s'] + reg:>9.2f}{_gb(o['maxrss']):>9}{o['rmse_m'] * 1000:>9.1f}"
            )
        out.append("\n".join(lines))
    if results.get("rollup"):
        r = results["rollup"]
        out.append(
            f"roll-up (rules + plan) over {r['dates']} dates x {r['elements']} elements: {r['seconds_median'] * 1000:.1f} ms median of {results['rollup_repeat']}"
        )
    if results.get("whole"):
        lines = [
            "the whole path a user runs: progress-pipeline run --export (fresh lake; subprocess)",
            f"{'':34}{'wall s':>9}{'CPU s':>9}{'peak GB':>9}{'stages s':>10}{'the rest':>10}{'lake/scans':>12}",
        ]
        for key, w in results["whole"].items():
            size, variant = key.split("/")
            stages = sum(results["runs"]["coverage"][size]["stages"][st]["wall_s"] for st in EPOCH_STAGES)
            stages += results["runs"]["coverage"][size]["stages"]["virtual_cloud"]["wall_s"]
            ratio = (w["assets_bytes"] + w["lineage_bytes"]) / w["scans_bytes"]
            lines.append(
                f"{f'{float(size):g} M, {variant}':34}{w['wall_s']:>9.1f}{w['cpu_s']:>9.1f}{_gb(w['maxrss']):>9}"
                f"{stages:>10.1f}{w['wall_s'] - stages:>10.1f}{ratio:>12.2f}"
            )
        lines.append(
            "(stages: the default method's virtual cloud + ingest/register/segment/measure from the table above; "
            "lake/scans: assets + lineage bytes over the scan files' bytes, landing and reports not counted)"
        )
        out.append("\n".join(lines))
    if results.get("dagster"):
        d = results["dagster"]
        out.append(
            f"Dagster (ephemeral instance, {d['dates']}-date demo at 0.2 M points/epoch): all dates {d['all_dates_s']:.1f} s; "
            f"one date partition (a new upload) {d['one_date_partition_s']:.2f} s; poc_table roll-up {d['poc_table_s']:.2f} s; "
            f"all roll-ups ({', '.join(d['rollup_assets'])}) {d['all_rollups_s']:.2f} s"
        )
    m = results["machine"]
    out.append(
        f"machine: {m.get('cpu', '?')}, {m['cpus']} CPUs, {m.get('memory_gib', '?')} GiB; load average {results['load_before']} before, {results['load_after']} after\n"
        + "versions: "
        + ", ".join(f"{k} {v}" for k, v in m["versions"].items())
    )
    return "\n\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="progress-pipeline bench", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--sizes",
        default=",".join(str(s) for s in DEFAULT_SIZES),
        help="million points per epoch, comma-separated (default 1,3,6,12)",
    )
    parser.add_argument("--methods", default="coverage,spr811", help="methods to time (default coverage,spr811)")
    parser.add_argument(
        "--compare-size",
        type=float,
        default=COMPARE_SIZE,
        help="size (M) of the comparison with open3d (default 6; 0 = none)",
    )
    parser.add_argument(
        "--o3d-iterations", type=int, default=O3D_MAX_ITERATIONS, help="open3d ICP iteration cap (default 30)"
    )
    parser.add_argument(
        "--workdir",
        default=os.environ.get("PROGRESS_PIPELINE_BENCH_DIR", "/tmp/progress_pipeline_bench"),
        help="where workloads are generated and cached",
    )
    parser.add_argument("--regenerate", action="store_true", help="rebuild the workloads")
    parser.add_argument("--rollup-dates", type=int, default=20)
    parser.add_argument(
        "--dagster",
        action="store_true",
        help="also time a date partition and the roll-up assets through Dagster (9-date demo, ~1-2 min)",
    )
    parser.add_argument(
        "--whole",
        action="store_true",
        help="also time the whole path a user runs (run --export, and --no-report) at each size, default method",
    )
    parser.add_argument("--json", help="write all measurements here")
    parser.add_argument("--markdown", help="write the tables here")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        spec = json.loads(args.child)
        print(json.dumps(CHILDREN[spec["kind"]](spec)))
        return 0

    sizes = [float(s) for s in args.sizes.split(",") if s.strip()]
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    workdir = Path(args.workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    results = {
        "sizes": sizes,
        "methods": methods,
        "runs": {m: {} for m in methods},
        "decode": {},
        "machine": machine(),
        "load_before": " ".join(f"{x:.2f}" for x in os.getloadavg()),
        "started": dt.datetime.now().isoformat(timespec="seconds"),
    }
    t_start = time.perf_counter()
    for size in sizes:
        project = workload(workdir, size, args.regenerate)
        print(f"[bench] {size:g} M points: {project}", file=sys.stderr)
        results["decode"][_key(size)] = run_child({"kind": "decode", "project": str(project)})
        for method in methods:
            r = run_child({"kind": "method", "method": method, "project": str(project)})
            results["runs"][method][_key(size)] = r
            print(
                f"[bench]   {method}: {sum(r['stages'][s]['wall_s'] for s in EPOCH_STAGES):.1f} s, peak {_gb(r['maxrss'])} GB",
                file=sys.stderr,
            )
    if args.compare_size:
        size = float(args.compare_size)
        if size not in sizes:
            raise SystemExit(f"--compare-size {size:g} must be one of --sizes")
        project = workload(workdir, size)
        print(f"[bench] open3d baseline at {size:g} M points", file=sys.stderr)
        results["compare"] = {
            "size": size,
            "open3d": run_child({"kind": "open3d", "project": str(project), "max_iterations": args.o3d_iterations}),
        }
    results["rollup_repeat"] = 50
    results["rollup"] = run_child(
        {
            "kind": "rollup",
            "project": str(workload(workdir, sizes[0])),
            "dates": args.rollup_dates,
            "repeat": results["rollup_repeat"],
        }
    )
    if args.whole and "coverage" in methods:
        results["whole"] = {}
        for size in sizes:
            project = workload(workdir, size)
            for variant, no_report in (("export", False), ("no-report", True)):
                print(f"[bench] run --export ({variant}) at {size:g} M", file=sys.stderr)
                spec = {"kind": "whole", "project": str(project), "no_report": no_report, "tmp": str(workdir)}
                results["whole"][f"{_key(size)}/{variant}"] = run_child(spec)
    if args.dagster:
        print("[bench] Dagster: 9-date demo, one partition, roll-ups", file=sys.stderr)
        results["dagster"] = run_child({"kind": "dagster", "points": 200_000})
    results["load_after"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
    results["bench_seconds"] = time.perf_counter() - t_start
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    text = format_tables(results)
    print(text)
    if args.markdown:
        Path(args.markdown).write_text("```\n" + text + "\n```\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
