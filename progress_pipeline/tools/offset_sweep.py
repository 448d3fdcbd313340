"""The registration sweep (issue 14, item 4): how each method copes when a date's georeference is off.

A demo project's date is copied into a one-date project whose scan files are moved as a drifting GNSS/IMU
would move them: every pass's LAS header offset shifted by the same vector (x, y or z), or every point turned
about the site (the control points' centre) by a heading error. The control points stay as they were, so the
project's coarse step puts the design where the date *should* be; the fine step has to find the rest or refuse.
The ground truth moves with the files (``truth/drift.csv``), so the registration error is scored against
where the date really is. Per case: accepted or refused (the one line), the error against truth, and the
largest POC difference from the clean (unshifted) copy of the same date.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import laspy
import numpy as np
import pandas as pd

from ..errors import PipelineError
from ..io.project import load_project
from ..io.scans import scan_date

SWEEP_DATES = ["2018-06-22", "2018-07-24", "2018-08-22"]
SHIFTS_M = [0.1, 0.25, 0.5, 1.0, 2.0, 5.0]
HEADINGS_DEG = [0.5, 1.0, 2.0, 5.0]
AXES = "xyz"


@dataclass(frozen=True)
class Case:
    """One way a date's files are off: ``shift`` (m, scan CRS) added to every point, then ``heading`` (degrees,
    counter-clockwise) about the site. The clean case is neither."""

    shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    heading: float = 0.0

    @property
    def name(self) -> str:
        if self.heading:
            return f"heading {self.heading:+g} deg"
        for axis, value in zip(AXES, self.shift):
            if value:
                return f"{axis} {value:+g} m"
        return "clean"

    @property
    def slug(self) -> str:
        return self.name.replace(" ", "").replace("+", "p").replace("-", "m").replace(".", "_")


def sweep_cases(shifts=SHIFTS_M, headings=HEADINGS_DEG, negative: bool = False) -> list[Case]:
    """The clean case, every shift along x, y and z (and its opposite with ``negative``), every heading."""
    cases = [Case()]
    for value in shifts:
        for k in range(3):
            for sign in (1.0, -1.0) if negative else (1.0,):
                s = [0.0, 0.0, 0.0]
                s[k] = sign * value
                cases.append(Case(shift=tuple(s)))
    for degrees in headings:
        for sign in (1.0, -1.0) if negative else (1.0,):
            cases.append(Case(heading=sign * degrees))
    return cases


def case_matrix(case: Case, pivot: np.ndarray) -> np.ndarray:
    """The 4x4 move of the case in the scan CRS (absolute coordinates)."""
    move = np.eye(4)
    move[:3, 3] = case.shift
    if case.heading:
        a = np.radians(case.heading)
        turn = np.eye(4)
        turn[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
        turn[:3, 3] = pivot - turn[:3, :3] @ pivot
        move = turn @ move
    return move


def _move_las(path: Path, dest: Path, case: Case, pivot: np.ndarray, unit_scale: float) -> None:
    """Copy a LAS/LAZ pass with the case applied: a shift only changes the header offsets (the integers stay
    as they are, as a re-georeferenced file would); a heading rewrites the coordinates."""
    shift_units = np.asarray(case.shift, dtype=np.float64) / unit_scale
    if case.heading:
        las = laspy.read(path)
        move = case_matrix(case, pivot / unit_scale)
        moved = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)]) @ move[:3, :3].T
        moved += move[:3, 3]
        las.x, las.y, las.z = moved[:, 0], moved[:, 1], moved[:, 2]
        las.write(dest)
    else:  # the same integers under shifted offsets: the public header's offsets and bounds, patched in place
        data = bytearray(path.read_bytes())
        offsets = np.frombuffer(bytes(data[155:179]), dtype="<f8") + shift_units
        bounds = np.frombuffer(bytes(data[179:227]), dtype="<f8").reshape(3, 2) + shift_units[:, None]
        data[155:179] = offsets.astype("<f8").tobytes()
        data[179:227] = bounds.astype("<f8").tobytes()
        dest.write_bytes(bytes(data))


def make_case(base: Path, date: str, case: Case, dest: Path) -> Path:
    """A one-date project at ``dest``: ``base``'s design, plan and control points, the date's passes moved by
    ``case``, its truth moved with them. Written into a sibling and renamed (never half a project)."""
    dest = Path(dest)
    if (dest / "project.toml").is_file():
        return dest
    partial = dest.with_name(dest.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)
    partial.mkdir(parents=True)
    shutil.copytree(base / "design", partial / "design")
    for name in ("project.toml", "schedule.csv", "precedence.csv", "control_points.csv"):
        if (base / name).is_file():
            shutil.copy2(base / name, partial / name)
    project = load_project(base)
    control = pd.read_csv(base / "control_points.csv")
    pivot = control[["scan_x", "scan_y", "scan_z"]].to_numpy(dtype=float).mean(axis=0)
    (partial / "scans").mkdir()
    files = sorted(p for p in (base / "scans").iterdir() if scan_date(p).isoformat() == date)
    if not files:
        raise ValueError(f"{base}: no scan of {date}")
    for path in files:
        _move_las(path, partial / "scans" / path.name, case, pivot, project.config.unit_scale)
    (partial / "truth").mkdir()
    truth = pd.read_csv(base / "truth" / "truth.csv", dtype={"date": str})
    truth[truth["date"] == date].to_csv(partial / "truth" / "truth.csv", index=False)
    drift = pd.read_csv(base / "truth" / "drift.csv", dtype={"date": str})
    drift = drift[drift["date"] == date].reset_index(drop=True)
    move = case_matrix(case, pivot)
    scan = np.array([[drift.loc[0, f"scan_{i}{j}"] for j in range(4)] for i in range(4)], dtype=float)
    moved = move @ scan
    for i in range(4):
        for j in range(4):
            drift.loc[0, f"scan_{i}{j}"] = moved[i, j]
    drift.to_csv(partial / "truth" / "drift.csv", index=False)
    (partial / "truth" / "case.json").write_text(
        json.dumps({"date": date, "shift": case.shift, "heading": case.heading})
    )
    if dest.exists():
        shutil.rmtree(dest)
    partial.rename(dest)
    return dest


def poc_difference(clean: pd.DataFrame, other: pd.DataFrame) -> tuple[float, int]:
    """(largest |POC difference| over the elements both runs measured, elements whose POC is known in one run
    and unknown in the other)."""
    both = clean[["element", "poc"]].merge(other[["element", "poc"]], on="element", suffixes=("_clean", "_case"))
    a, b = both["poc_clean"], both["poc_case"]
    known = a.notna() & b.notna()
    diff = float((a[known] - b[known]).abs().max()) if known.any() else 0.0
    return diff, int((a.isna() != b.isna()).sum())


def run_case(folder: Path, method: str, virtual=None):
    """One case through the stages (``stages.py``, as the assets compose them, without a lake: the sweep's
    hundred runs share one virtual cloud). Returns (registration row, POC table); a refused date raises."""
    from .. import stages
    from ..method import build_method

    project = load_project(folder)
    config = project.config.replace(method=method)
    virtual = virtual if virtual is not None else stages.virtual_cloud(project.elements, config)
    coarse = stages.coarse_registration(
        config,
        project.control_points,
        project.epochs,
        project.scan_origin,
        virtual,
        folder / "scans",
        project.crs_transform,
    )
    scan = stages.ingest(project.epochs[0], config, project.scan_origin, stages.scan_box(virtual, coarse))
    m = build_method(config)
    registration = stages.register(m, virtual, scan, coarse)
    segments = stages.segment(m, virtual, registration, scan)
    raw = stages.measure(m, virtual, registration, segments, scan, project.elements)
    poc = stages.roll_up(raw, virtual.names, project.precedence, project.schedule, config, project.elements)
    return stages.registration_row(scan, registration, coarse), poc


def run_sweep(
    work: Path,
    methods: list[str],
    dates: list[str] | None = None,
    cases: list[Case] | None = None,
    preset: str = "test",
    log=None,
    base: Path | None = None,
) -> pd.DataFrame:
    """Every case of every date through each method; one row per case."""
    from .. import stages
    from ..simulate import generate_demo_project
    from .evaluation import registration_errors

    work = Path(work)
    dates = list(dates or SWEEP_DATES)
    cases = list(cases or sweep_cases())
    if Case() not in cases:
        cases.insert(0, Case())
    if base is None:
        base = work / ("demo-" + preset + "-" + "-".join(d.replace("-", "") for d in dates))
        if not (base / "project.toml").is_file():
            generate_demo_project(base, preset=preset, overwrite=True, dates=dates)
    base_project = load_project(base)
    virtual = stages.virtual_cloud(base_project.elements, base_project.config)  # one cloud for every case
    rows = []
    for date in dates:
        for method in methods:
            clean_poc = None
            for case in sorted(cases, key=lambda c: c != Case()):  # the clean case first
                folder = make_case(base, date, case, work / "cases" / f"{date}-{case.slug}")
                row = {"date": date, "method": method, "case": case.name}
                started = time.perf_counter()
                try:
                    reg_row, poc = run_case(folder, method, virtual)
                except PipelineError as err:
                    row.update({"accepted": False, "seconds": round(time.perf_counter() - started, 1)})
                    row["refusal"] = str(err)
                    row.update({k: v for k, v in getattr(err, "figures", {}).items() if k.startswith("gate_")})
                else:
                    project = load_project(folder)
                    reg = registration_errors(project, pd.DataFrame([reg_row])).iloc[0]
                    row.update(
                        {
                            "accepted": True,
                            "seconds": round(time.perf_counter() - started, 1),
                            "error_cm": round(100 * float(reg["registration_error_m"]), 2),
                            "rotation_error_deg": round(float(reg["rotation_error_deg"]), 3),
                        }
                    )
                    if case == Case():
                        clean_poc = poc
                    if clean_poc is not None:
                        diff, flipped = poc_difference(clean_poc, poc)
                        row.update({"poc_max_diff": diff, "poc_known_flips": flipped})
                    row.update({k: v for k, v in reg_row.items() if k.startswith("gate_")})  # the gate's figures
                rows.append(row)
                if log:
                    log(json.dumps(row, default=str))
    return pd.DataFrame(rows)


# Points of POC a pose a millimetre from the clean one may move (a cell on an element's edge changes side).
POC_TOLERANCE = 2.0


def verdict(row: pd.Series) -> str:
    """What a case's outcome is, by the issue's acceptance: ``ok`` (accepted within 2 cm of the truth and with
    the clean run's POC, within ``POC_TOLERANCE`` and no element turned known/unknown), ``refused``, or
    ``WRONG`` (accepted while off, or with another POC)."""
    if not row["accepted"]:
        return "refused"
    clean_poc = row.get("poc_max_diff", 0) <= POC_TOLERANCE and row.get("poc_known_flips", 0) == 0
    return "ok" if row["error_cm"] <= 2.0 and clean_poc else "WRONG"


def sweep_table(df: pd.DataFrame) -> pd.DataFrame:
    """One line per case and method, a column per date: ``ok 0.6 cm`` / ``refused`` / ``WRONG 47 cm, POC ±76``."""

    def cell(r):
        v = verdict(r)
        if v == "refused":
            return "refused"
        text = f"{v} {r['error_cm']:.1f} cm"
        if r.get("poc_max_diff", 0) or r.get("poc_known_flips", 0):
            text += f", POC ±{r['poc_max_diff']:.0f}"
            if r.get("poc_known_flips", 0):
                text += f" ({int(r['poc_known_flips'])} known/unknown)"
        return text

    df = df.copy()
    df["cell"] = df.apply(cell, axis=1)
    order = list(dict.fromkeys(df["case"]))
    table = df.pivot_table(index=["method", "case"], columns="date", values="cell", aggfunc="first")
    table = table.reset_index()
    table["case"] = pd.Categorical(table["case"], categories=order, ordered=True)
    return table.sort_values(["method", "case"]).reset_index(drop=True)
