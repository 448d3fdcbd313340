"""Small text inputs: project.toml, schedule.csv, precedence.csv, control_points.csv; atomic CSV writing.

These files are tiny and hand-edited, so they are parsed row by row to give line numbers in errors.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import config
from ..config import ProjectConfig, RegistrationConfig, SamplingConfig, ScheduleConfig, Thresholds
from ..errors import ConfigError, InputError
from ..model import ControlPoints
from ._atomic import atomic_output

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

NAME_RE = re.compile(r"^[a-z0-9-]+$")
_DATE_RE = re.compile(r"^\d{4}-\d{2}-\d{2}$")

# ------------------------------------------------------------------------------------------ project.toml


def _is_number(v: Any) -> bool:
    # TOML booleans are Python bools, which are ints: do not let `match = true` pass as 1.
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _positive(key: str, v: Any, path: Path) -> float:
    if not (_is_number(v) and v > 0):
        raise ConfigError(path, f"{key} must be a positive number, got {v!r}")
    return float(v)


def _non_negative(key: str, v: Any, path: Path) -> float:
    if not (_is_number(v) and v >= 0):
        raise ConfigError(path, f"{key} must be a number >= 0, got {v!r}")
    return float(v)


def _percent(key: str, v: Any, path: Path) -> float:
    if not (_is_number(v) and 0 <= v <= 100):
        raise ConfigError(path, f"{key} must be a number from 0 to 100, got {v!r}")
    return float(v)


def _positive_int(key: str, v: Any, path: Path) -> int:
    if not (isinstance(v, int) and not isinstance(v, bool) and v > 0):
        raise ConfigError(path, f"{key} must be a positive integer, got {v!r}")
    return int(v)


def _spacing(key: str, v: Any, path: Path) -> float:
    if not (_is_number(v) and 0 < v <= 1):
        raise ConfigError(path, f"{key} must be a number > 0 and <= 1 (metres), got {v!r}")
    return float(v)


def _choice(choices: Sequence[str]):
    def check(key: str, v: Any, path: Path) -> str:
        if v not in choices:
            raise ConfigError(path, f"{key} must be one of {', '.join(choices)}, got {v!r}")
        return v

    return check


def _field_name(key: str, v: Any, path: Path) -> str:
    if not (isinstance(v, str) and v.strip()):
        raise ConfigError(path, f"{key} must be the name of an activity code or custom field, got {v!r}")
    return v.strip()


# table -> key -> validator; the dataclass defaults fill whatever is left out.
_TABLES = {
    "registration": (
        RegistrationConfig,
        {
            "coarse": _choice(config.COARSE_MODES),
            "icp_tolerance": _positive,
            "icp_max_iterations": _positive_int,
            "crop_margin": _non_negative,
        },
    ),
    "thresholds": (
        Thresholds,
        {
            "match": _positive,
            "cluster": _positive,
            "top_slice": _positive,
            "successor_complete": _percent,
            "min_matches": _positive_int,
            "max_rmse": _positive,
        },
    ),
    "sampling": (SamplingConfig, {"spacing": _spacing}),
    "schedule": (ScheduleConfig, {"element_field": _field_name}),
}


def project_config_from_dict(data: dict[str, Any], path: Path | str | None = None) -> ProjectConfig:
    """Validate a parsed project.toml (``path`` only names the source in errors)."""
    kwargs: dict[str, Any] = {}
    for key in data:
        if key not in ("name", "units", "method") and key not in _TABLES:
            raise ConfigError(path, f"unknown key '{key}'")
    if "name" not in data:
        raise ConfigError(path, "missing required key 'name'")
    name = data["name"]
    if not (isinstance(name, str) and NAME_RE.match(name)):
        raise ConfigError(path, f"name must match [a-z0-9-]+ (lower-case letters, digits, '-'), got {name!r}")
    kwargs["name"] = name
    if "units" in data:
        kwargs["units"] = _choice(tuple(config.UNIT_TO_METRES))("units", data["units"], path)
    # config.METHODS is read now, not at import: later methods register themselves by extending it.
    kwargs["method"] = _choice(tuple(config.METHODS))("method", data.get("method", config.DEFAULT_METHOD), path)
    for table, (cls, validators) in _TABLES.items():
        if table not in data:
            continue
        values = data[table]
        if not isinstance(values, dict):
            raise ConfigError(path, f"{table} must be a table ([{table}]), got {values!r}")
        parsed = {}
        for key, value in values.items():
            if key not in validators:
                raise ConfigError(path, f"unknown key '{table}.{key}'")
            parsed[key] = validators[key](f"{table}.{key}", value, path)
        kwargs[table] = cls(**parsed)
    return ProjectConfig(**kwargs)


def read_project_toml(path: Path) -> ProjectConfig:
    """project.toml -> ProjectConfig; unknown keys and bad values are ConfigErrors."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise InputError(path, "file not found") from None
    except IsADirectoryError:
        raise InputError(path, "is a folder, expected a file") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(path, f"invalid TOML: {' '.join(str(err).split())}") from None
    except UnicodeDecodeError as err:
        raise ConfigError(path, f"invalid TOML: not UTF-8 text ({err.reason})") from None
    return project_config_from_dict(data, path)


# ------------------------------------------------------------------------------------------------- CSV


def _csv_rows(path: Path, header: Sequence[str]) -> list[tuple[int, list[str]]]:
    """(line number, stripped cells) of every non-blank data row, after checking the header exactly."""
    try:
        text = path.read_text(encoding="utf-8-sig")  # -sig: Excel writes a byte-order mark
    except FileNotFoundError:
        raise InputError(path, "file not found") from None
    except IsADirectoryError:
        raise InputError(path, "is a folder, expected a file") from None
    except UnicodeDecodeError as err:
        raise InputError(path, f"not UTF-8 text ({err.reason})") from None
    reader = csv.reader(io.StringIO(text))
    rows: list[tuple[int, list[str]]] = []
    seen_header = False
    try:
        for cells in reader:
            cells = [c.strip() for c in cells]
            if not any(cells):
                continue
            if not seen_header:
                if cells != list(header):
                    raise InputError(
                        path, f"line {reader.line_num}: header must be {','.join(header)}, got {','.join(cells)}"
                    )
                seen_header = True
                continue
            if len(cells) != len(header):
                raise InputError(path, f"line {reader.line_num}: expected {len(header)} fields, got {len(cells)}")
            rows.append((reader.line_num, cells))
    except csv.Error as err:
        raise InputError(path, f"line {reader.line_num}: {' '.join(str(err).split())}") from None
    if not seen_header:
        raise InputError(path, f"empty file; expected the header {','.join(header)}")
    return rows


def _element(path: Path, line: int, name: str, known: set[str]) -> str:
    if name not in known:
        raise InputError(path, f"line {line}: unknown element '{name}' (not in design/)")
    return name


def read_schedule(path: Path, element_names: Sequence[str]) -> pd.DataFrame:
    """schedule.csv -> DataFrame(element str, date datetime.date, planned_poc float), sorted."""
    path = Path(path)
    known = set(element_names)
    rows = _csv_rows(path, ("element", "date", "planned_poc"))
    elements, dates, pocs = [], [], []
    first_line: dict[tuple[str, dt.date], int] = {}
    for line, (element, date_text, poc_text) in rows:
        _element(path, line, element, known)
        try:
            if not _DATE_RE.match(date_text):  # fromisoformat (3.11) also takes 20180622 and 2018-W25-5
                raise ValueError(date_text)
            date = dt.date.fromisoformat(date_text)
        except ValueError:
            raise InputError(path, f"line {line}: bad date {date_text!r}; expected YYYY-MM-DD") from None
        try:
            poc = float(poc_text)
        except ValueError:
            poc = math.nan
        if not (0 <= poc <= 100):  # also false for nan
            raise InputError(path, f"line {line}: planned_poc must be a number from 0 to 100, got {poc_text!r}")
        if (element, date) in first_line:
            raise InputError(
                path,
                f"line {line}: duplicate row for '{element}' on {date} (first on line {first_line[element, date]})",
            )
        first_line[element, date] = line
        elements.append(element)
        dates.append(date)
        pocs.append(poc)
    df = pd.DataFrame(
        {
            "element": pd.Series(elements, dtype=object),
            "date": pd.Series(dates, dtype=object),
            "planned_poc": pd.Series(pocs, dtype=np.float64),
        }
    )
    return df.sort_values(["element", "date"], kind="stable").reset_index(drop=True)


def read_precedence(path: Path, element_names: Sequence[str]) -> tuple[tuple[str, str], ...]:
    """precedence.csv -> ((predecessor, successor), ...) in file order, duplicates dropped; no cycles."""
    path = Path(path)
    known = set(element_names)
    edges: list[tuple[str, str]] = []
    seen: set[tuple[str, str]] = set()
    for line, (pred, succ) in _csv_rows(path, ("predecessor", "successor")):
        _element(path, line, pred, known)
        _element(path, line, succ, known)
        if pred == succ:
            raise InputError(path, f"line {line}: element '{pred}' cannot precede itself")
        if (pred, succ) not in seen:
            seen.add((pred, succ))
            edges.append((pred, succ))
    cycle = _find_cycle(edges)
    if cycle:
        raise InputError(path, "precedence cycle: " + " -> ".join(cycle))
    return tuple(edges)


def _find_cycle(edges: Sequence[tuple[str, str]]) -> list[str] | None:
    """A cycle as [a, b, ..., a], or None (iterative DFS, deterministic order)."""
    graph: dict[str, list[str]] = {}
    for a, b in edges:
        graph.setdefault(a, []).append(b)
        graph.setdefault(b, [])
    state = dict.fromkeys(graph, 0)  # 0 new, 1 on the stack, 2 done
    for start in graph:
        if state[start]:
            continue
        stack = [(start, iter(graph[start]))]
        path = [start]
        state[start] = 1
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                state[node] = 2
                stack.pop()
                path.pop()
            elif state[child] == 1:
                return path[path.index(child) :] + [child]
            elif state[child] == 0:
                state[child] = 1
                stack.append((child, iter(graph[child])))
                path.append(child)
    return None


CONTROL_HEADER = ("design_x", "design_y", "design_z", "scan_x", "scan_y", "scan_z")


def read_control_points(path: Path, scale: float) -> ControlPoints:
    """control_points.csv -> ControlPoints in metres (not origin-subtracted); >= 3 non-collinear pairs."""
    path = Path(path)
    rows = _csv_rows(path, CONTROL_HEADER)
    values = np.empty((len(rows), 6), dtype=np.float64)
    for i, (line, cells) in enumerate(rows):
        for j, text in enumerate(cells):
            try:
                values[i, j] = float(text)
            except ValueError:
                values[i, j] = math.nan
            if not math.isfinite(values[i, j]):
                raise InputError(path, f"line {line}: {CONTROL_HEADER[j]} must be a number, got {text!r}")
    if len(values) < 3:
        raise InputError(path, f"needs at least 3 control point pairs, got {len(values)}")
    values *= float(scale)
    for label, pts in (("design", values[:, :3]), ("scan", values[:, 3:])):
        # Rigid registration from point pairs is undetermined when the points lie on a line.
        s = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
        if s[1] < 1e-3 * s[0] or s[1] < 0.05:
            raise InputError(
                path, f"the {label} control points are (nearly) collinear; pick at least 3 points not on one line"
            )
    return ControlPoints(design=values[:, :3].copy(), scan=values[:, 3:].copy(), source=path)


def write_csv_atomic(df: pd.DataFrame, path: Path) -> None:
    """df.to_csv without index, written to a temp file and moved into place."""
    data = df.to_csv(index=False, lineterminator="\n").encode("utf-8")
    with atomic_output(Path(path)) as f:
        f.write(data)
