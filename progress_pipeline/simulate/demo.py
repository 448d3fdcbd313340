"""The built-in demo project: a Truax-Creek-like bridge scanned weekly by a simulated mobile lidar.

``generate_demo_project`` writes a project folder exactly as SPEC.md's input contract, plus ``truth/``
(ground truth the pipeline must never read: true POC, per-date drift, trajectories, per-point hit
categories, all knobs). Same arguments -> byte-identical files: every random draw comes from a stream
keyed by (seed, date, purpose), so a subset of dates reproduces the same files for those dates, and no
file holds a timestamp.
"""

from __future__ import annotations

import datetime as dt
import io
import json
import shutil
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import laspy
import numpy as np
import pandas as pd

from ..io._atomic import atomic_output
from ..io.meshes import write_stl
from ..io.scans import write_las
from .bridge import ELEMENT_NAMES, BridgeLayout, control_points_design, design_elements, get_layout
from .georef import SCAN_CRS_WKT, Drift, Georef, apply, apply_relative, random_drift
from .ifc_model import write_bridge_ifc
from .lidar import (
    CATEGORY_CODES,
    RayScene,
    ScannerConfig,
    Trajectory,
    lane_trajectory,
    plan_azimuth_steps,
    simulate_pass,
)
from .scene import build_scene, built_volume_fraction
from .timeline import (
    DATES,
    PASSES,
    SITE_NOTES,
    as_date,
    date_index,
    precedence_pairs,
    schedule_table,
    site_state,
    truth_table,
)

PRESETS: dict[str, int] = {"test": 500_000, "report": 4_000_000}  # points per epoch, summed over passes
RUN_IN = 25.0  # the drive starts/ends this far beyond the end panels
LANE_CENTER = 1.95  # lane centre from the curb face
CONTROL_NOISE = 0.005  # picking noise of the control points, metres (1 sigma)
SCAN_ORIGIN_ROUND = 1.0  # LAS origin: the georef translation rounded to whole metres


@dataclass(frozen=True)
class PassResult:
    trajectory: Trajectory
    points: np.ndarray  # (N, 3) design frame, float64
    categories: np.ndarray  # (N,) uint8
    southbound: bool
    azimuth_steps: int  # per revolution and beam, chosen for the point budget


@dataclass(frozen=True)
class EpochResult:
    date: dt.date
    passes: tuple[PassResult, ...]
    scanner: ScannerConfig  # the configuration asked for (azimuth steps are per pass)
    drift: Drift


def _stream(seed: int, date: dt.date | None, purpose: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), 0 if date is None else date.toordinal(), int(purpose)])


def lanes(layout: BridgeLayout) -> tuple[float, float]:
    """Lateral positions (design y) of the northbound and southbound lane centres."""
    y_sw0, _ = layout.sidewalk_y
    return layout.parapet_base + LANE_CENTER, y_sw0 - LANE_CENTER


def date_trajectories(layout: BridgeLayout, state, n_passes: int, cfg: ScannerConfig, rng: np.random.Generator):
    """Straight drives past the site, alternating direction, each slightly offset across the lane.

    Until the southbound half opens (10/22) every pass uses the northbound lane, the one adjacent to
    the southbound construction."""
    nb, sb = lanes(layout)
    a0, a1 = layout.approach_xi
    x0, x1 = a0 - RUN_IN, a1 + RUN_IN
    z = (layout.acws_thickness if state.acws else 0.0) + cfg.sensor_height
    out = []
    for k in range(n_passes):
        southbound = k % 2 == 1
        y = (sb if (southbound and state.southbound_open) else nb) + rng.uniform(-0.35, 0.35)
        speed = cfg.speed_mps * rng.uniform(0.85, 1.15)
        a, b = (x1, x0) if southbound else (x0, x1)
        out.append((lane_trajectory(a, b, y, z, speed, layout.tan_skew), southbound))
    return out


def simulate_epoch(
    layout: BridgeLayout,
    date: dt.date,
    *,
    seed: int,
    points_per_epoch: int,
    passes: int,
    scanner: ScannerConfig,
    drift_scale: float,
) -> EpochResult:
    """Scene, trajectories and ray casting for one scan date (design frame; no files)."""
    state = site_state(date)
    scene = build_scene(layout, state, seed=seed)
    rays = RayScene(scene)
    trajs = date_trajectories(layout, state, passes, scanner, _stream(seed, date, 1))
    per_pass = [points_per_epoch // passes + (1 if k < points_per_epoch % passes else 0) for k in range(passes)]
    results = []
    for k, ((traj, southbound), n) in enumerate(zip(trajs, per_pass)):
        cfg = plan_azimuth_steps(rays, [traj], scanner, n, _stream(seed, date, 20 + k))
        pts, cats = simulate_pass(rays, traj, cfg, _stream(seed, date, 10 + k), max_points=n)
        if len(pts) < n:  # the pilot under-estimated the returns: once more, denser
            cfg = replace(cfg, azimuth_steps=int(np.ceil(cfg.azimuth_steps * 1.1 * n / max(len(pts), 1))))
            pts, cats = simulate_pass(rays, traj, cfg, _stream(seed, date, 30 + k), max_points=n)
        results.append(PassResult(traj, pts, cats, southbound, cfg.azimuth_steps))
    drift = random_drift(_stream(seed, date, 3), layout.center, drift_scale)
    return EpochResult(date, tuple(results), scanner, drift)


# ------------------------------------------------------------------------------------------ writing


def _atomic_bytes(path: Path, data: bytes) -> None:
    with atomic_output(path) as f:
        f.write(data)


def _atomic_text(path: Path, text: str) -> None:
    _atomic_bytes(path, text.encode("utf-8"))


def _csv(df: pd.DataFrame) -> str:
    return df.to_csv(index=False, lineterminator="\n")


def _write_scan(path: Path, points: np.ndarray, origin: np.ndarray, date: dt.date, crs: bool) -> None:
    """LAS/LAZ (atomic, via io.scans.write_las), classification 0, header creation date = the scan date
    (laspy would stamp today's date, and the files would differ from one day to the next); with ``crs`` the
    CRS's WKT record."""
    vlrs = [laspy.vlrs.known.WktCoordinateSystemVlr(SCAN_CRS_WKT)] if crs else []
    write_las(path, points, origin, classification=np.zeros(len(points), dtype=np.uint8), creation_date=date, vlrs=vlrs)


def _npy_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


def _matrix_columns(prefix: str, T: np.ndarray) -> dict[str, float]:
    return {f"{prefix}_{i}{j}": float(T[i, j]) for i in range(4) for j in range(4)}


def _project_name(layout: BridgeLayout) -> str:
    return "truax-creek-demo" if layout.name == "truax" else f"{layout.name}-demo"


def _project_toml(name: str, coarse: str = "control-points") -> str:
    return (
        f'name = "{name}"\n'
        'units = "m"\n'
        "\n"
        "[registration]\n"
        f'coarse = "{coarse}"\n'
        "\n"
        "[thresholds]\n"
        "match = 0.07\n"
        "cluster = 1.5\n"
        "successor_complete = 80\n"
    )


_TRUTH_README = """\
Ground truth of a simulated demo project. The pipeline must not read anything in this folder.

truth.csv          element,date,true_poc (%, the fraction of the element actually built, measured along
                   the direction it is built: across = east->west, along = south->north, lifts = upward),
                   then direction and volume_fraction
drift.csv          per date: the georeferencing drift D (design frame, rotation about the deck centre, then
                   translation; drift_ij) and the full design->scan transform scan_ij = G @ D
trajectories.csv   sensor positions per revolution (design frame and scan CRS, drift included)
hits/DATE_passN.npy  per-point hit category (uint8, same order as the points of scans/DATE_passN.*);
                   codes in scenario.json ("categories"); 30 = outlier return
scenario.json      every knob, the georeference G, the scanner, per-pass details
"""


def _resolve_dates(dates) -> list[dt.date]:
    if dates is None:
        return list(DATES)
    chosen = sorted({as_date(d) for d in dates})
    for d in chosen:
        date_index(d)  # raises for a date outside Table 5.1
    if not chosen:
        raise ValueError("dates is empty")
    return chosen


def _prepare_dest(dest: Path, overwrite: bool, files: tuple[str, ...] = ()) -> None:
    """An empty folder for a generated project; with ``overwrite`` only a generated one (truth/scenario.json) is
    cleared: its design, scans and truth folders and the named top-level ``files``."""
    if dest.exists() and any(dest.iterdir()):
        if not overwrite:
            raise FileExistsError(f"{dest}: folder exists and is not empty (use overwrite=True for a generated folder)")
        if not (dest / "truth" / "scenario.json").is_file():
            raise FileExistsError(f"{dest}: not a generated project folder (no truth/scenario.json); refusing")
        for sub in ("design", "scans", "truth"):
            if (dest / sub).is_dir():
                shutil.rmtree(dest / sub)
        for name in files:
            (dest / name).unlink(missing_ok=True)
    dest.mkdir(parents=True, exist_ok=True)


DESIGNS = ("stl", "ifc")


def _write_stl_design(dest: Path, L: BridgeLayout, G: np.ndarray, seed: int) -> None:
    """One STL per element, schedule.csv (Table 5.4), precedence.csv and surveyed control points."""
    for element, (v, f) in design_elements(L).items():
        write_stl(dest / "design" / f"{element}.stl", v, f)

    sched = schedule_table()
    sched["date"] = [d.isoformat() for d in sched["date"]]
    sched["planned_poc"] = sched["planned_poc"].astype(int)
    _atomic_text(dest / "schedule.csv", _csv(sched))
    _atomic_text(dest / "precedence.csv", _csv(pd.DataFrame(precedence_pairs(), columns=["predecessor", "successor"])))

    cp_design = control_points_design(L)
    cp_scan = apply(G, cp_design) + _stream(seed, None, 4).normal(0.0, CONTROL_NOISE, cp_design.shape)
    cp = pd.DataFrame(
        np.hstack([cp_design, cp_scan]), columns=["design_x", "design_y", "design_z", "scan_x", "scan_y", "scan_z"]
    )
    _atomic_text(dest / "control_points.csv", cp.to_csv(index=False, lineterminator="\n", float_format="%.4f"))


def generate_demo_project(
    dest: Path,
    preset: str = "test",
    seed: int = 811,
    layout: str | BridgeLayout = "truax",
    noise: float | None = None,
    passes: int | None = None,
    drift: float | None = None,
    bearing: float | None = None,
    dates=None,
    points_per_epoch: int | None = None,
    overwrite: bool = False,
    scanner: ScannerConfig | None = None,
    design: str = "stl",
    name: str | None = None,
    scan_crs: bool = True,
) -> Path:
    """Write a demo project folder at ``dest`` and return its path.

    preset            "test" (~0.5 M points per epoch) or "report" (~4 M, as the report's 2.3-6.3 M)
    seed              every random draw (terrain undulation, trajectories, noise, drift, control points)
    layout            "truax" or "long-skewed" (or a BridgeLayout)
    noise             range noise sigma in metres (default 0.035)
    passes            passes per date (default: Table 5.1, 2-3)
    drift             scale of the per-date georeferencing drift (default 1: up to 3 cm, 0.05 deg yaw,
                      0.02 deg tilts; 0 = none)
    bearing           direction of the bridge axis in the scan CRS, degrees from grid north (default 17)
    dates             subset of the nine scan dates (ISO strings or dates); default all nine
    points_per_epoch  overrides the preset's point count
    design            "stl": one STL per element plus schedule.csv, precedence.csv, control_points.csv (the SPEC
                      contract); "ifc": one IFC 4.3 model (design/<project>.ifc: tessellated elements, a map
                      conversion to the scans' CRS, the plan as a work schedule) and nothing else, coarse = none
    name              the project's name (default truax-creek-demo, or <layout>-demo; -ifc appended for an IFC)
    scan_crs          the scan files carry their CRS (NAD83 / UTM zone 10N, metres; a LAS 1.4 WKT record), so a
                      project.toml with the wrong ``units`` fails on it; False: no CRS (only the data can tell)
    """
    dest = Path(dest)
    L = get_layout(layout)
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; expected one of {', '.join(PRESETS)}")
    n_epoch = int(points_per_epoch if points_per_epoch is not None else PRESETS[preset])
    if n_epoch < 1000:
        raise ValueError("points_per_epoch must be at least 1000")
    cfg = scanner or ScannerConfig()
    if noise is not None:
        cfg = replace(cfg, range_sigma=float(noise))
    drift_scale = 1.0 if drift is None else float(drift)
    chosen = _resolve_dates(dates)
    georef = Georef() if bearing is None else Georef(bearing_deg=float(bearing))
    G = georef.matrix()
    scan_origin = np.round(np.asarray(georef.origin) / SCAN_ORIGIN_ROUND) * SCAN_ORIGIN_ROUND

    if design not in DESIGNS:
        raise ValueError(f"unknown design format {design!r}; expected one of {', '.join(DESIGNS)}")
    _prepare_dest(dest, overwrite)
    name = name or _project_name(L) + ("-ifc" if design == "ifc" else "")  # its own landing folder in a shared lake
    _atomic_text(dest / "project.toml", _project_toml(name, "none" if design == "ifc" else "control-points"))

    if design == "ifc":  # the design, its georeference, the plan and the precedence all in one model
        write_bridge_ifc(dest / "design" / f"{name}.ifc", L, georef, name)
    else:
        _write_stl_design(dest, L, G, seed)

    drift_rows, traj_rows, pass_meta = [], [], []
    for d in chosen:
        n_passes = int(passes) if passes is not None else PASSES[date_index(d)]
        epoch = simulate_epoch(
            L, d, seed=seed, points_per_epoch=n_epoch, passes=n_passes, scanner=cfg, drift_scale=drift_scale
        )
        D = epoch.drift.matrix()
        S = G @ D
        for k, p in enumerate(epoch.passes, start=1):
            suffix = ".laz" if k % 2 == 0 else ".las"
            fname = f"{d.isoformat()}_pass{k}{suffix}"
            _write_scan(dest / "scans" / fname, apply_relative(S, p.points, scan_origin), scan_origin, d, scan_crs)
            _atomic_bytes(dest / "truth" / "hits" / f"{d.isoformat()}_pass{k}.npy", _npy_bytes(p.categories))
            tr = p.trajectory
            n_rev = tr.revolutions(epoch.scanner.rotation_hz)
            t = np.minimum(np.arange(n_rev + 1) / epoch.scanner.rotation_hz, tr.duration)
            pos = tr.positions(t)
            pos_scan = apply(S, pos)
            for r in range(len(t)):
                traj_rows.append((d.isoformat(), k, r, t[r], *pos[r], *pos_scan[r]))
            pass_meta.append(
                {
                    "date": d.isoformat(),
                    "pass": k,
                    "file": f"scans/{fname}",
                    "points": int(len(p.points)),
                    "direction": "southbound" if p.southbound else "northbound",
                    "lane_y": float(tr.start[1]),
                    "speed_mps": float(tr.speed),
                    "sensor_z": float(tr.start[2]),
                    "azimuth_steps": int(p.azimuth_steps),
                }
            )
        dr = epoch.drift
        drift_rows.append(
            {
                "date": d.isoformat(),
                "tx_m": dr.translation[0],
                "ty_m": dr.translation[1],
                "tz_m": dr.translation[2],
                "yaw_deg": dr.yaw_deg,
                "pitch_deg": dr.pitch_deg,
                "roll_deg": dr.roll_deg,
                "pivot_x": dr.pivot[0],
                "pivot_y": dr.pivot[1],
                "pivot_z": dr.pivot[2],
                **_matrix_columns("drift", D),
                **_matrix_columns("scan", S),
            }
        )

    truth = truth_table(chosen)
    truth["volume_fraction"] = [
        round(built_volume_fraction(L, e, p / 100.0), 4) for e, p in zip(truth["element"], truth["true_poc"])
    ]
    truth["date"] = [d.isoformat() for d in truth["date"]]
    _atomic_text(dest / "truth" / "truth.csv", _csv(truth))
    _atomic_text(dest / "truth" / "drift.csv", _csv(pd.DataFrame(drift_rows)))
    traj = pd.DataFrame(
        traj_rows, columns=["date", "pass", "revolution", "time_s", "x", "y", "z", "scan_x", "scan_y", "scan_z"]
    )
    _atomic_text(
        dest / "truth" / "trajectories.csv", traj.to_csv(index=False, lineterminator="\n", float_format="%.4f")
    )
    _atomic_text(dest / "truth" / "README.txt", _TRUTH_README)

    scenario = {
        "project": name,
        "design": design,
        "layout": asdict(L),
        "preset": preset,
        "seed": int(seed),
        "points_per_epoch": n_epoch,
        "drift_scale": drift_scale,
        "dates": [d.isoformat() for d in chosen],
        "site_notes": {d.isoformat(): SITE_NOTES[date_index(d)] for d in chosen},
        "scanner": {k: v for k, v in asdict(cfg).items() if k != "azimuth_steps"},
        "passes": pass_meta,
        "georef": {"bearing_deg": georef.bearing_deg, "origin": list(georef.origin), "design_to_scan": G.tolist()},
        "las_origin": scan_origin.tolist(),
        "control_point_noise_m": CONTROL_NOISE,
        "categories": {str(v): k for k, v in CATEGORY_CODES.items()},
        "elements": list(ELEMENT_NAMES),
        "classification_in_scans": "all 0; per-point categories are in truth/hits only",
    }
    _atomic_text(dest / "truth" / "scenario.json", json.dumps(scenario, indent=2, sort_keys=True) + "\n")
    return dest
