"""Write a family site as a project folder (SPEC "Project folder (input contract)") plus truth/.

Same seed and arguments -> byte-identical files: every draw comes from a stream keyed by (seed, purpose,
date index, pass), and no file holds a timestamp. truth/ holds what the pipeline must never read.
"""

from __future__ import annotations

import io
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ...config import UNIT_TO_METRES
from ...io._atomic import atomic_output
from ...io.meshes import write_stl
from ...io.scans import write_las
from ..demo import _prepare_dest
from ..georef import Georef, apply, apply_relative, invert, random_drift
from .clutter import Plant, draw_vegetation
from .design import Design, design_bridge
from .params import P_CONTROL, P_DRIFT, BridgeParams, draw_params, stream
from .scanning import scan_date, stations
from .sequence import Sequence, build_sequence
from .site import CLUTTER, SiteDate, build_site_scene, category_codes, site_dates
from .terrain import formation, site_crop
from .truth import CATEGORIES, precedence_table, schedule_table, truth_rows
from .visibility import screening

GENERATOR_VERSION = "1"
POINTS_PER_METRE = 3000  # of the crop's length along the axis, per epoch (a ~30 m span: ~250 k points)
CONTROL_NOISE = 0.005  # m, picking noise of the control points (1 sigma)


@dataclass(frozen=True)
class FamilySite:
    params: BridgeParams
    design: Design
    sequence: Sequence
    states: tuple[SiteDate, ...]
    plants: tuple[Plant, ...]

    @property
    def name(self) -> str:
        return f"family-{self.params.seed}"


def family_site(seed: int, **overrides) -> FamilySite:
    """The bridge of ``seed`` and its construction, scan dates and clutter (no files, no ray casting)."""
    params = draw_params(seed, **overrides)
    design = design_bridge(params)
    sequence = build_sequence(design)
    return FamilySite(params, design, sequence, tuple(site_dates(design, sequence)), draw_vegetation(design))


def site_truth(site: FamilySite, dates: list[int] | None = None) -> pd.DataFrame:
    """truth.csv's rows without ray casting the scans (the scenes and the visibility only)."""
    rows = []
    for state in [site.states[k] for k in (range(len(site.states)) if dates is None else dates)]:
        scene = build_site_scene(site.design, site.sequence, state, site.plants)
        shares = screening(site.design.elements, scene, stations(site.design, state))
        rows += truth_rows(site.design, site.sequence, state, shares)
    return pd.DataFrame(rows)


def default_points(design: Design) -> int:
    crop = site_crop(design)
    return int(round(POINTS_PER_METRE * (crop.xi[1] - crop.xi[0]), -3))


# ------------------------------------------------------------------------------------------ files


def _atomic_bytes(path: Path, data: bytes) -> None:
    with atomic_output(path) as f:
        f.write(data)


def _atomic_text(path: Path, text: str) -> None:
    _atomic_bytes(path, text.encode("utf-8"))


def _csv(df: pd.DataFrame, **kwargs) -> str:
    return df.to_csv(index=False, lineterminator="\n", **kwargs)


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


def _obj_text(vertices: np.ndarray, faces: np.ndarray) -> str:
    """Wavefront OBJ with float64 text coordinates (STL's float32 loses centimetres at state-plane sizes)."""
    lines = [f"v {x:.4f} {y:.4f} {z:.4f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def _matrix_columns(prefix: str, T: np.ndarray) -> dict[str, float]:
    return {f"{prefix}_{i}{j}": float(T[i, j]) for i in range(4) for j in range(4)}


def _prepare(dest: Path, overwrite: bool) -> None:
    _prepare_dest(dest, overwrite, ("project.toml", "schedule.csv", "precedence.csv", "control_points.csv"))


def _project_toml(site: FamilySite) -> str:
    p = site.params
    return (
        f'name = "{site.name}"\n'
        f'units = "{p.units}"\n'
        "\n"
        "[registration]\n"
        f'coarse = "{p.coarse}"\n'
        "\n"
        "[thresholds]\n"
        "match = 0.07\n"
        "cluster = 1.5\n"
        "successor_complete = 80\n"
    )


_TRUTH_README = """\
Ground truth of a simulated family bridge (progress_pipeline.simulate.family). The pipeline must not read
anything in this folder.

truth.csv          element,date,true_poc (%, the fraction actually built along the direction it is built),
                   direction, volume_fraction, kind, category (one per cell: forms, other, fill-flush,
                   not-started, partial-lifts, partial-slab, complete-screened, complete; see
                   simulate/family/truth.py), screened_share, top_share
drift.csv          per date: the georeferencing drift D (design frame, rotation about the deck centre, then
                   translation; drift_ij) and scan_ij, the exact transform from the design files' coordinates
                   (converted to metres) to the scans' coordinates (metres): G @ D with the design in its local
                   frame (coarse = control-points), G @ D @ G^-1 with the design already in the scans' CRS
                   (coarse = none)
trajectories.csv   the knots of every pass's drive (design frame and scan CRS, drift included, metres)
hits/DATE_passN.npy  per-point hit category (uint8, same order as the points of scans/DATE_passN.*);
                   codes in scenario.json ("categories"); 30 = outlier return
scenario.json      every knob, the construction sequence, per-date states, passes, the georeference G
"""


def write_project(
    dest: Path,
    site: FamilySite,
    points_per_epoch: int | None = None,
    dates: list[int] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write ``site`` at ``dest``: ``dates`` picks scan dates by index (default all)."""
    dest = Path(dest)
    p, design, sequence = site.params, site.design, site.sequence
    chosen = [site.states[k] for k in (range(len(site.states)) if dates is None else sorted(set(dates)))]
    if not chosen:
        raise ValueError("no scan date chosen")
    n_epoch = int(points_per_epoch if points_per_epoch is not None else default_points(design))
    scale = UNIT_TO_METRES[p.units]
    G = Georef(bearing_deg=p.bearing_deg, origin=p.origin).matrix()
    scan_origin = np.round(np.asarray(p.origin))
    design_in_scan_crs = p.coarse == "none"
    to_file = G if design_in_scan_crs else np.eye(4)  # local design frame -> the design files' frame
    codes = category_codes(design)

    _prepare(dest, overwrite)
    _atomic_text(dest / "project.toml", _project_toml(site))
    for name, el in design.elements.items():
        v, f = el.mesh
        v_file = apply(to_file, v) / scale
        if design_in_scan_crs:
            _atomic_text(dest / "design" / f"{name}.obj", _obj_text(v_file, f))
        else:
            write_stl(dest / "design" / f"{name}.stl", v_file, f)
    schedule = schedule_table(design, sequence)
    schedule = schedule[schedule["date"].isin([s.key for s in chosen])]
    _atomic_text(dest / "schedule.csv", _csv(schedule))
    _atomic_text(dest / "precedence.csv", _csv(precedence_table(sequence)))
    if not design_in_scan_crs:
        _atomic_text(dest / "control_points.csv", _control_points(site, G, scale))

    truth, drift_rows, traj_rows, pass_meta, state_meta = [], [], [], [], []
    for state in chosen:
        scene = build_site_scene(design, sequence, state, site.plants)
        scanned = scan_date(design, scene, state, codes, n_epoch)
        D = random_drift(stream(p.seed, P_DRIFT, state.index), design.center, p.drift_scale).matrix()
        S_local = G @ D  # local design frame -> scans
        S_file = S_local @ invert(to_file)
        fmt = _formats(p, state, len(scanned))
        for k, (sp, suffix) in enumerate(zip(scanned, fmt), start=1):
            fname = f"{state.key}_pass{k}{suffix}"
            write_las(
                dest / "scans" / fname,
                apply_relative(S_local, sp.points, scan_origin),
                scan_origin,
                scale=scale,
                classification=np.zeros(len(sp.points), dtype=np.uint8),
                creation_date=state.date,
            )
            _atomic_bytes(dest / "truth" / "hits" / f"{state.key}_pass{k}.npy", _npy(sp.categories))
            world = apply(S_local, sp.polyline)
            for j, (a, b) in enumerate(zip(sp.polyline, world)):
                traj_rows.append((state.key, k, j, *a, *b))
            pass_meta.append(
                {
                    "date": state.key,
                    "pass": k,
                    "file": f"scans/{fname}",
                    "points": int(len(sp.points)),
                    "line": sp.plan.line,
                    "side": sp.plan.side,
                    "reverse": sp.plan.reverse,
                    "range_sigma_m": sp.noise,
                    "azimuth_steps": sp.azimuth_steps,
                }
            )
        shares = screening(design.elements, scene, stations(design, state))
        truth += truth_rows(design, sequence, state, shares)
        drift_rows.append({"date": state.key, **_matrix_columns("drift", D), **_matrix_columns("scan", S_file)})
        state_meta.append(_state_summary(state))

    _atomic_text(dest / "truth" / "truth.csv", _csv(pd.DataFrame(truth)))
    _atomic_text(dest / "truth" / "drift.csv", _csv(pd.DataFrame(drift_rows)))
    traj = pd.DataFrame(traj_rows, columns=["date", "pass", "knot", "x", "y", "z", "scan_x", "scan_y", "scan_z"])
    _atomic_text(dest / "truth" / "trajectories.csv", _csv(traj, float_format="%.4f"))
    _atomic_text(dest / "truth" / "README.txt", _TRUTH_README)
    scenario = {
        "generator": "progress_pipeline.simulate.family",
        "generator_version": GENERATOR_VERSION,
        "project": site.name,
        "seed": p.seed,
        "params": {k: (v.isoformat() if hasattr(v, "isoformat") else v) for k, v in asdict(p).items()},
        "points_per_epoch": n_epoch,
        "dates": [s.key for s in chosen],
        "elements": {name: el.kind for name, el in design.elements.items()},
        "sequence": {
            name: {
                "direction": plan.direction,
                "pours": [[pp.day, pp.planned, pp.fraction] for pp in plan.pours],
                "forms": [[w.start, w.end, w.lo, w.hi] for w in plan.forms],
            }
            for name, plan in sequence.plans.items()
        },
        "states": state_meta,
        "passes": pass_meta,
        "georef": {"bearing_deg": p.bearing_deg, "origin": list(p.origin), "design_to_scan": G.tolist()},
        "design_frame": "scan CRS (coarse = none)" if design_in_scan_crs else "local",
        "las_origin": scan_origin.tolist(),
        "control_point_noise_m": CONTROL_NOISE,
        "categories": {str(v): k for k, v in sorted(codes.items(), key=lambda kv: kv[1])},
        "cell_categories": list(CATEGORIES),
        "clutter": list(CLUTTER),
        "classification_in_scans": "all 0; per-point categories are in truth/hits only",
    }
    _atomic_text(dest / "truth" / "scenario.json", json.dumps(scenario, indent=2, sort_keys=True, default=float) + "\n")
    return dest


def _formats(p: BridgeParams, state: SiteDate, n: int) -> list[str]:
    if p.scan_format in ("las", "laz"):
        return [f".{p.scan_format}"] * n
    first = int(stream(p.seed, P_CONTROL, 100 + state.index).integers(2))
    return [(".las", ".laz")[(first + k) % 2] for k in range(n)]


def _control_points(site: FamilySite, G: np.ndarray, scale: float) -> str:
    """Six surveyed ground monuments around the site (design and scan coordinates, project units)."""
    design, p = site.design, site.params
    far = p.abutment_back + p.approach_length + 4.0
    xi = np.array([-far, -far, design.length / 2, design.length / 2, design.length + far, design.length + far])
    y = np.array([-5.0, design.width + 5.0] * 3)
    xy = design.xy(xi, y)
    z = formation(design, xy)[0]
    pts = np.column_stack([xy, z])
    scan = apply(G, pts) + stream(p.seed, P_CONTROL).normal(0.0, CONTROL_NOISE, pts.shape)
    cp = pd.DataFrame(
        np.hstack([pts, scan]) / scale, columns=["design_x", "design_y", "design_z", "scan_x", "scan_y", "scan_z"]
    )
    return _csv(cp, float_format="%.4f")


def _state_summary(state: SiteDate) -> dict:
    return {
        "date": state.key,
        "day": state.day,
        "built": {k: round(v, 4) for k, v in state.built.items()},
        "forms": {k: [round(a, 4), round(b, 4)] for k, (a, b) in state.forms.items()},
        "falsework": list(state.falsework),
        "spoil": [asdict(s) for s in state.spoil],
        "vehicles": [asdict(v) for v in state.vehicles],
        "railings": list(state.railings),
        "barrier": state.barrier,
        "acws": state.acws,
    }


def generate_family_project(
    dest: Path,
    seed: int,
    points_per_epoch: int | None = None,
    dates: list[int] | None = None,
    overwrite: bool = False,
    **overrides,
) -> Path:
    """Draw the bridge of ``seed`` (``overrides``: knobs to pin) and write its project folder at ``dest``."""
    return write_project(dest, family_site(seed, **overrides), points_per_epoch, dates, overwrite)
