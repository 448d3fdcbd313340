"""Small text inputs: project.toml, schedule.csv, precedence.csv, control_points.csv; atomic CSV writing.

These files are tiny and hand-edited, so they are parsed row by row to give line numbers in errors.
"""

from __future__ import annotations

import csv
import datetime as dt
import graphlib
import io
import math
import re
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pydantic

from ..config import NAME_PATTERN, ProjectConfig, Section
from ..errors import ConfigError, InputError
from ..model import ControlPoints
from ._atomic import atomic_output

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

_DATE_RE = re.compile(r"^\d{4}-\d{2}-\d{2}$")

# ------------------------------------------------------------------------------------------ project.toml


def _bounds(info) -> dict:
    out = {}
    for m in info.metadata:
        for key in ("gt", "ge", "lt", "le"):
            if getattr(m, key, None) is not None:
                out[key] = getattr(m, key)
    return out


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _expected(info) -> str:
    """What a project.toml value must be, from the field's type and bounds (one phrase)."""
    kind = info.annotation
    args = typing.get_args(kind)
    if typing.get_origin(kind) is typing.Literal:
        return "must be one of " + ", ".join(args)
    b = _bounds(info)
    if kind is int:
        if b.get("gt") == 0 and "le" not in b:
            return "must be a positive integer"
        low = f"> {b['gt']}" if "gt" in b else f">= {b.get('ge', 0)}"
        return f"must be an integer {low}" + (f" and <= {b['le']}" if "le" in b else "")
    if kind is str:
        if any(getattr(m, "pattern", None) == NAME_PATTERN for m in info.metadata):
            return "must match [a-z0-9-]+ (lower-case letters, digits, '-'; not starting or ending with '-')"
        return "must be a name without leading or trailing spaces"
    if typing.get_origin(kind) is tuple:
        item = args[0] if args else float
        if item is str or typing.get_origin(item) is typing.Annotated:  # texts (owners, e-mail addresses)
            return f"must be a list of {info.description}"
        return "must be a list of positive numbers"
    if "le" in b:
        if b.get("ge") == 0:
            return f"must be a number from 0 to {_fmt(b['le'])}"
        low = f"> {_fmt(b['gt'])}" if "gt" in b else f">= {_fmt(b.get('ge', 0))}"
        return f"must be a number {low} and <= {_fmt(b['le'])}"
    if b.get("gt") == 0:
        return "must be a positive number"
    if "ge" in b:
        return f"must be a number >= {_fmt(b['ge'])}"
    return "must be a number"


def _config_problem(error: dict) -> str:
    """One pydantic error as project.toml's one-line problem (the key, what it must be, what it was)."""
    loc = [str(part) for part in error["loc"] if not isinstance(part, int)]
    key = ".".join(loc)
    kind = error["type"]
    if kind == "extra_forbidden":
        return f"unknown key '{key}'"
    if kind == "missing":
        return f"missing required key '{key}'"
    model, info = ProjectConfig, None
    for part in loc:
        info = model.model_fields.get(part)
        if info is None:
            break
        model = info.annotation
    if isinstance(model, type) and issubclass(model, Section):
        return f"{key} must be a table ([{key}]), got {error['input']!r}"
    if info is None:
        return f"{key}: {error['msg']}"
    return f"{key} {_expected(info)}, got {error['input']!r}"


def project_config_from_dict(data: dict[str, Any], path: Path | str | None = None) -> ProjectConfig:
    """Validate a parsed project.toml (``path`` only names the source in errors): the first problem, one line."""
    if isinstance(data, dict):
        # TOML arrays are lists; the config's sequences are tuples (frozen).
        data = {
            k: ({kk: tuple(vv) if isinstance(vv, list) else vv for kk, vv in v.items()} if isinstance(v, dict) else v)
            for k, v in data.items()
        }
    try:
        return ProjectConfig.model_validate(data)
    except pydantic.ValidationError as err:
        raise ConfigError(path, _config_problem(err.errors()[0])) from None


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
    """A cycle as [a, b, ..., a] starting at its node named first in ``edges``, or None (graphlib finds it)."""
    graph: dict[str, list[str]] = {}
    for a, b in edges:
        graph.setdefault(b, []).append(a)  # graphlib takes each node's predecessors
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as err:
        cycle = list(err.args[1][:-1])  # each node precedes the next
        first = {n: i for i, n in reversed(list(enumerate(x for e in edges for x in e)))}
        k = min(range(len(cycle)), key=lambda i: first[cycle[i]])
        return cycle[k:] + cycle[:k] + [cycle[k]]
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
