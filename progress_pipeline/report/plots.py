"""Tables as pictures: the progress heat map (report Table 5.5), the difference map against the plan
(Table 5.6), the S-curve of overall progress, per-element schedule variance in days, plan vs actual per date.

Decisions (also in ``report/README.md``):

* Difference bands. difference = as-built - as-planned POC in percentage points (positive = more built than
  planned). |d| <= 5 is "close enough", 5 < |d| <= 10 "check", |d| > 10 "unacceptable". The report's
  Table 5.6 marks -6..+6 yellow (convex-hull limitations, read as on plan) and larger errors red; we use
  +-5 / +-10 because those are the evaluation bins of SPEC.md ("12 of 108 cells beyond +-5, 4 beyond +-10"),
  so the picture counts the same cells the evaluation does. (The report's printed Table 5.6 values are
  planned - built; ours have the opposite sign, as SPEC.md defines the difference.)
* S-curve weights. Overall progress = sum(w_e * POC_e) / sum(w_e) with w_e the element's design surface
  area (sum of its mesh triangle areas, m^2): always defined, unlike volume, which needs closed meshes.
  ``element_weights(..., by="volume")`` gives design volumes (absolute divergence-theorem volume) instead.
  A planned POC the schedule does not give yet (before the element's first scheduled date) counts as 0.
* Schedule variance (days) of element e on scan date d with as-built POC p: if p is above the plan on d, the
  first date after d on which the plan reaches p, minus d (positive: ahead); if p is below the plan, the last
  date before d on which the plan was still at or below p, minus d (negative: behind); 0 when equal. The plan
  is the schedule interpolated linearly in time (constant after its last date, undefined before its first).
  Within +-5 points of the plan (the "close enough" band) counts as 0 days: on a flat stretch of the plan a
  convex-hull error of a few points would otherwise read as weeks (the report's 35 % vs planned 30 %).
  Edge cases: NaN with a note when the plan never reaches p ("beyond the plan"), when the plan is above p
  from its first date ("behind since the plan starts"), or when the element has no schedule; a scan date
  before the element's first scheduled date with p = 0 is 0 days (nothing planned, nothing built).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterable, Mapping
from pathlib import Path

import matplotlib.dates as mdates
import numpy as np
import pandas as pd
from matplotlib.colors import BoundaryNorm, LinearSegmentedColormap, ListedColormap, TwoSlopeNorm
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..method.planning import day_ordinal, schedule_curves
from ..model import ElementMesh
from ._png import DPI, figure, write_png
from .status import STATUS_COLOURS, STATUS_LABELS, element_status

# ----------------------------------------------------------------------------------------- constants

CLOSE_ENOUGH = 5.0  # |as-built - as-planned| <= this: "close enough"
UNACCEPTABLE = 10.0  # beyond this: "unacceptable"; in between: "check"
BAND_COLOURS = {"close": "#e8f5e9", "check": "#ffca28", "unacceptable": "#e53935", "none": "#eeeeee"}
BAND_LABELS = {
    "close": f"|diff| \u2264 {CLOSE_ENOUGH:g}: close enough",
    "check": f"{CLOSE_ENOUGH:g} < |diff| \u2264 {UNACCEPTABLE:g}: check",
    "unacceptable": f"|diff| > {UNACCEPTABLE:g}: unacceptable",
    "none": "no planned value",
}
POC_CMAP = LinearSegmentedColormap.from_list("poc", ["#f7f7f7", "#d9f0d3", "#a6dba0", "#5aae61", "#1b7837"])
VARIANCE_CLIP = 30.0  # days; the variance colours saturate beyond +-30 days
VARIANCE_CMAP = LinearSegmentedColormap.from_list("variance", ["#c62828", "#ef9a9a", "#f7f7f7", "#90caf9", "#1565c0"])

# grid figures (heat map, difference map, variance map): fixed inches per cell and margins, so the pixel size
# is a function of the table's shape only -- see grid_size()
_CELL_W, _CELL_H = 0.8, 0.42
_LEFT, _RIGHT, _TOP, _BOTTOM = 2.3, 2.6, 0.9, 0.75
_MAX_NAME = 26  # element names longer than this are shortened in pictures (never in tables)
S_CURVE_SIZE = (1100, 620)  # pixels


def grid_size(n_elements: int, n_dates: int) -> tuple[int, int]:
    """Pixel (width, height) of the heat map, difference map and variance map for that table shape."""
    w = _LEFT + _RIGHT + max(n_dates, 3) * _CELL_W
    h = _TOP + _BOTTOM + max(n_elements, 3) * _CELL_H
    return int(round(w * DPI)), int(round(h * DPI))


def bars_size(n_elements: int) -> tuple[int, int]:
    """Pixel (width, height) of the plan-vs-actual bar chart."""
    return 1000, int(round((1.3 + max(n_elements, 3) * 0.42) * DPI))


# ----------------------------------------------------------------------------------------- helpers


def _elements(poc_df: pd.DataFrame) -> list[str]:
    return list(dict.fromkeys(poc_df["element"]))


def _dates(poc_df: pd.DataFrame) -> list[str]:
    return sorted(dict.fromkeys(str(d)[:10] for d in poc_df["scan_date"]))


def element_by_date(poc_df: pd.DataFrame, value: str) -> pd.DataFrame:
    """Element x scan date table of one column, elements in their first-seen order, dates ascending."""
    df = poc_df.assign(scan_date=poc_df["scan_date"].map(lambda d: str(d)[:10]))
    table = df.pivot(index="element", columns="scan_date", values=value)
    return table.reindex(index=_elements(poc_df), columns=_dates(poc_df))


def date_labels(dates: Iterable[str]) -> list[str]:
    """M/D as in the report when all dates share a year, else M/D/YY."""
    ds = [dt.date.fromisoformat(str(d)[:10]) for d in dates]
    one_year = len({d.year for d in ds}) <= 1
    return [f"{d.month}/{d.day}" if one_year else f"{d.month}/{d.day}/{d.year % 100:02d}" for d in ds]


def plain(text: str) -> str:
    """User text (an element's file name) as matplotlib shows it literally: an unescaped '$' pair would be
    parsed as mathtext (``Deck_$x$``: italics at best, a parse error that fails the report at worst)."""
    return str(text).replace("$", r"\$")


def _short(name: str) -> str:
    """An element name for a picture: shortened past ``_MAX_NAME`` characters, shown literally."""
    return plain(name if len(name) <= _MAX_NAME else name[: _MAX_NAME - 1] + "\u2026")


def _text_colour(rgba) -> str:
    r, g, b = rgba[:3]
    return "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.55 else "white"


def _grid_figure(table: pd.DataFrame, title: str, subtitle: str):
    n_el, n_d = table.shape
    w, h = grid_size(n_el, n_d)
    fig = figure(w, h)
    W, H = w / DPI, h / DPI
    ax = fig.add_axes(
        [
            _LEFT / W,
            _BOTTOM / H,
            (max(n_d, 3) * _CELL_W) / W * (n_d / max(n_d, 3)),
            (max(n_el, 3) * _CELL_H) / H * (n_el / max(n_el, 3)),
        ]
    )
    fig.text(0.2 / W, 1 - 0.32 / H, title, ha="left", va="center", fontsize=13, weight="bold")
    fig.text(0.2 / W, 1 - 0.62 / H, subtitle, ha="left", va="center", fontsize=9, color="#555555")
    # Before the ticks are made: each tick then takes its markers once (a change after rebuilds every tick's
    # markers, ~0.4 ms each, a third of a 20-date grid's drawing); the same picture.
    ax.tick_params(which="both", length=0)
    ax.set_xticks(np.arange(n_d))
    ax.set_xticklabels(date_labels(table.columns), fontsize=10)
    ax.set_yticks(np.arange(n_el))
    ax.set_yticklabels([_short(str(e)) for e in table.index], fontsize=10)
    ax.set_xlim(-0.5, n_d - 0.5)
    ax.set_ylim(n_el - 0.5, -0.5)
    ax.set_xticks(np.arange(n_d + 1) - 0.5, minor=True)
    ax.set_yticks(np.arange(n_el + 1) - 0.5, minor=True)
    ax.grid(which="minor", color="white", linewidth=1.5)
    for spine in ax.spines.values():
        spine.set_visible(False)
    years = sorted({str(c)[:4] for c in table.columns})
    ax.set_xlabel("scan date" + (f" ({years[0]})" if len(years) == 1 else ""), fontsize=10)
    return fig, ax


def _cell_texts(ax, values: np.ndarray, colours: np.ndarray, fmt) -> None:
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            v = values[i, j]
            ax.text(
                j,
                i,
                fmt(v),
                ha="center",
                va="center",
                fontsize=10,
                color=_text_colour(colours[i, j]) if np.isfinite(v) else "#757575",
            )


# ----------------------------------------------------------------------------------------- heat map


def heat_map_png(poc_df: pd.DataFrame, path: Path, value: str = "poc", title: str | None = None) -> Path:
    """Elements x scan dates coloured by POC (0-100 %), the number in each cell, like Table 5.5."""
    table = element_by_date(poc_df, value)
    values = table.to_numpy(dtype=float)
    default_title = {
        "poc": "As-built POC (%)",
        "planned_poc": "As-planned POC (%)",
        "poc_raw": "Measured POC of the day (%)",
    }
    fig, ax = _grid_figure(
        table, title or default_title.get(value, value), "per element and scan date; greener = more complete"
    )
    masked = np.ma.masked_invalid(values)
    cmap = POC_CMAP.with_extremes(bad=BAND_COLOURS["none"])
    image = ax.imshow(masked, cmap=cmap, vmin=0, vmax=100, aspect="auto", interpolation="nearest")
    colours = cmap(np.clip(np.nan_to_num(values) / 100.0, 0, 1))
    _cell_texts(ax, values, colours, lambda v: "\u2013" if not np.isfinite(v) else f"{v:.0f}")
    W, H = fig.get_size_inches()
    n_el, n_d = table.shape
    cax = fig.add_axes([(_LEFT + n_d * _CELL_W + 0.35) / W, _BOTTOM / H, 0.22 / W, n_el * _CELL_H / H])
    bar = fig.colorbar(image, cax=cax)
    bar.set_label("POC (%)", fontsize=10)
    return write_png(fig, path)


def difference_band(diff: float) -> str:
    """close | check | unacceptable | none (no planned value)."""
    if diff is None or not np.isfinite(diff):
        return "none"
    a = abs(diff)
    return "close" if a <= CLOSE_ENOUGH else ("check" if a <= UNACCEPTABLE else "unacceptable")


def difference_map_png(poc_df: pd.DataFrame, path: Path, title: str | None = None) -> Path:
    """As-built - as-planned POC per element and date in the three bands (Table 5.6), the signed value in each cell."""
    table = element_by_date(poc_df, "difference")
    values = table.to_numpy(dtype=float)
    fig, ax = _grid_figure(
        table,
        title or "As-built \u2212 as-planned POC (percentage points)",
        "positive = more built than planned; negative = behind the plan",
    )
    order = ["close", "check", "unacceptable", "none"]
    codes = np.vectorize(lambda v: order.index(difference_band(v)))(values) if values.size else values
    cmap = ListedColormap([BAND_COLOURS[k] for k in order])
    ax.imshow(codes, cmap=cmap, norm=BoundaryNorm(np.arange(5) - 0.5, 4), aspect="auto", interpolation="nearest")
    colours = cmap(codes.astype(int)) if values.size else np.zeros(values.shape + (4,))
    _cell_texts(
        ax, values, colours, lambda v: "\u2013" if not np.isfinite(v) else (f"{v:+.0f}" if round(v) != 0 else "0")
    )
    handles = [Patch(facecolor=BAND_COLOURS[k], edgecolor="#9e9e9e", label=BAND_LABELS[k]) for k in order]
    W, H = fig.get_size_inches()
    n_d = table.shape[1]
    fig.legend(
        handles=handles,
        loc="upper left",
        bbox_to_anchor=((_LEFT + n_d * _CELL_W + 0.2) / W, 1 - _TOP / H),
        fontsize=9,
        frameon=False,
        title="percentage points",
        title_fontsize=9,
    )
    return write_png(fig, path)


# ----------------------------------------------------------------------------------------- weights & S-curve


def element_weights(elements: Iterable[ElementMesh], by: str = "area") -> dict[str, float]:
    """Weight of each element for overall progress: design surface area (m^2, default) or volume (m^3).

    Both from trimesh: the area is the sum of the triangle areas; the volume is meaningful only for closed
    (watertight) meshes, so an element whose mesh is not gets its area instead."""
    if by not in ("area", "volume"):
        raise ValueError(f"unknown weighting {by!r}; expected 'area' or 'volume'")
    import trimesh  # here: a date run (the labelled cloud's pictures) needs the plots, not trimesh

    out = {}
    for e in elements:
        mesh = trimesh.Trimesh(
            np.asarray(e.vertices, dtype=np.float64), np.asarray(e.faces, dtype=np.int64), process=False
        )
        volume = abs(float(mesh.volume)) if by == "volume" and mesh.is_watertight else 0.0
        out[e.name] = volume if volume > 0 else float(mesh.area)
    return out


def _weights_for(elements: list[str], weights: Mapping[str, float]) -> np.ndarray:
    missing = [e for e in elements if e not in weights]
    if missing:
        raise ValueError(f"no weight for element(s) {', '.join(missing)}")
    w = np.array([float(weights[e]) for e in elements])
    if not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError("element weights must be finite, non-negative and not all zero")
    return w


def s_curve_table(poc_df: pd.DataFrame, weights: Mapping[str, float]) -> pd.DataFrame:
    """Overall progress per scan date: scan_date, planned_pct, actual_pct (weighted means of the POC table).

    A missing planned POC (schedule not started yet for that element) counts as 0 %."""
    elements = _elements(poc_df)
    w = _weights_for(elements, weights)
    rows = []
    for date in _dates(poc_df):
        day = poc_df[poc_df["scan_date"].map(lambda d: str(d)[:10]) == date].set_index("element").reindex(elements)
        actual = np.nan_to_num(day["poc"].to_numpy(dtype=float))
        planned = (
            np.nan_to_num(day["planned_poc"].to_numpy(dtype=float)) if "planned_poc" in day else np.zeros(len(elements))
        )
        rows.append(
            {"scan_date": date, "planned_pct": float(w @ planned / w.sum()), "actual_pct": float(w @ actual / w.sum())}
        )
    return pd.DataFrame(rows, columns=["scan_date", "planned_pct", "actual_pct"])


def planned_overall(schedule: pd.DataFrame, weights: Mapping[str, float], days: np.ndarray) -> np.ndarray:
    """Weighted planned % on the given day ordinals (each element's schedule linear in time; 0 before it starts)."""
    names = list(weights)
    w = _weights_for(names, weights)
    total = np.zeros(len(days))
    curves = schedule_curves(schedule)
    for name, wi in zip(names, w):
        if name not in curves:
            continue
        kd, kv = curves[name]
        values = np.interp(days, kd, kv)
        values[days < kd[0]] = 0.0
        total += wi * values
    return total / w.sum()


def s_curve_png(
    poc_df: pd.DataFrame,
    weights: Mapping[str, float],
    path: Path,
    schedule: pd.DataFrame | None = None,
    title: str | None = None,
    weights_label: str = "design surface area",
) -> Path:
    """Overall planned vs as-built progress over time. With ``schedule``, the planned curve follows the
    schedule day by day over its whole span; without, it joins the planned values on the scan dates."""
    table = s_curve_table(poc_df, weights)
    scan_days = np.array([day_ordinal(d) for d in table["scan_date"]], dtype=float)
    fig = figure(*S_CURVE_SIZE)
    ax = fig.add_axes([0.08, 0.13, 0.66, 0.72])
    fig.text(0.41, 0.94, title or "Overall progress: planned vs as-built", ha="center", fontsize=14, weight="bold")
    fig.text(0.41, 0.895, f"elements weighted by their {weights_label}", ha="center", fontsize=9, color="#555555")
    if schedule is not None and len(schedule):
        knots = np.array([day_ordinal(d) for d in schedule["date"]], dtype=float)
        lo, hi = min(knots.min(), scan_days.min()), max(knots.max(), scan_days.max())
        plan_days = np.arange(lo, hi + 1)
        plan_values = planned_overall(schedule, {e: weights[e] for e in _elements(poc_df)}, plan_days)
    else:
        plan_days, plan_values = scan_days, table["planned_pct"].to_numpy()
    to_dates = lambda ords: [dt.date.fromordinal(int(o)) for o in ords]  # noqa: E731
    ax.plot(
        to_dates(plan_days),
        plan_values,
        color="#546e7a",
        linestyle="--",
        linewidth=2.2,
        label="planned (schedule)",
        zorder=4,
    )
    ax.plot(
        to_dates(scan_days),
        table["planned_pct"],
        linestyle="none",
        marker="o",
        markersize=6,
        markerfacecolor="white",
        markeredgecolor="#546e7a",
        markeredgewidth=1.5,
        label="planned on scan dates",
        zorder=5,
    )
    ax.plot(
        to_dates(scan_days),
        table["actual_pct"],
        color="#2e7d32",
        linewidth=2.8,
        marker="o",
        markersize=8,
        label="as-built (lidar)",
        zorder=3,
    )
    for d, a in zip(to_dates(scan_days), table["actual_pct"]):
        ax.annotate(
            f"{a:.0f}%", (d, a), textcoords="offset points", xytext=(0, 9), ha="center", fontsize=9, color="#1b5e20"
        )
    ax.set_ylim(0, 105)
    ax.set_ylabel("complete (%)", fontsize=11)
    ax.grid(True, color="#e0e0e0")
    ax.xaxis.set_major_formatter(mdates.DateFormatter("%-m/%-d/%y"))
    for label in ax.get_xticklabels():
        label.set_fontsize(9)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=10, frameon=False)
    last = table.iloc[-1]
    gap = last["actual_pct"] - last["planned_pct"]
    summary = [
        f"latest scan {date_labels([last['scan_date']])[0]}:",
        f"as-built {last['actual_pct']:.0f}%",
        f"planned {last['planned_pct']:.0f}%",
        f"{'ahead' if gap > 0 else 'behind' if gap < 0 else 'on plan'} by {abs(gap):.0f} points"
        if round(gap)
        else "on plan",
    ]
    if schedule is not None and len(schedule):
        days, _ = _days_to_reach(plan_days, plan_values, float(scan_days[-1]), float(last["actual_pct"]), CLOSE_ENOUGH)
        if np.isfinite(days):
            summary.append(
                f"\u2248 {abs(days):.0f} days {'ahead' if days > 0 else 'behind'}"
                if round(days)
                else "\u2248 on schedule"
            )
    fig.text(0.765, 0.45, "\n".join(summary), fontsize=10, va="top", linespacing=1.6)
    return write_png(fig, path)


# ----------------------------------------------------------------------------------------- schedule variance


def _days_to_reach(
    days: np.ndarray, values: np.ndarray, day: float, actual: float, tolerance: float = 0.0
) -> tuple[float, str]:
    """(variance in days, note) of ``actual`` against the piecewise-linear plan (days ascending) on ``day``;
    within ``tolerance`` points of the plan counts as on schedule."""
    days, values = np.asarray(days, dtype=float), np.asarray(values, dtype=float)
    eps = 1e-6
    if not np.isfinite(actual):
        return np.nan, "no as-built POC"
    if day < days[0]:
        if actual <= eps:
            return 0.0, "before the plan starts"
        start_day, start_value = days[0], values[0]
        forward = [(start_day, start_value)] + list(zip(days[1:], values[1:]))
        if start_value >= actual - eps:
            return float(days[0] - day), "ahead of the plan's start"
    else:
        now = float(np.interp(day, days, values))
        if abs(actual - now) <= eps:
            return 0.0, ""
        if abs(actual - now) <= tolerance:
            return 0.0, f"within \u00b1{tolerance:g} points of the plan"
        if actual < now:  # behind: the last date before this one on which the plan was at or below `actual`
            back = [(day, now)] + [(d, v) for d, v in zip(days[::-1], values[::-1]) if d < day]
            for (b, vb), (a, va) in zip(back, back[1:]):
                if va <= actual + eps:
                    t = b if vb == va else b - (vb - actual) / (vb - va) * (b - a)
                    return float(t - day), ""
            return np.nan, "behind since the plan starts"
        forward = [(day, now)] + [(d, v) for d, v in zip(days, values) if d > day]
    for (a, va), (b, vb) in zip(forward, forward[1:]):  # ahead: the first later date the plan reaches `actual`
        if vb >= actual - eps:
            t = a if va >= actual - eps else a + (actual - va) / (vb - va) * (b - a)
            return float(t - day), ""
    return np.nan, "beyond the plan"


def schedule_variance(poc_df: pd.DataFrame, schedule_df: pd.DataFrame, tolerance: float = CLOSE_ENOUGH) -> pd.DataFrame:
    """Per element and scan date, how many days ahead (+) or behind (-) the plan the as-built POC is.

    An as-built POC within ``tolerance`` points of the plan on that date is on schedule (0 days; pass 0 for
    the strict value). Returns element, scan_date, variance_days (rounded to 0.1 day; NaN in the edge cases
    the module docstring lists), poc, planned_poc, note."""
    rows = []
    knots = schedule_curves(schedule_df)
    for _, r in poc_df.iterrows():
        date = str(r["scan_date"])[:10]
        poc = float(r["poc"]) if pd.notna(r["poc"]) else np.nan
        planned = float(r["planned_poc"]) if "planned_poc" in r and pd.notna(r["planned_poc"]) else np.nan
        if r["element"] not in knots:
            variance, note = np.nan, "no schedule"
        else:
            variance, note = _days_to_reach(*knots[r["element"]], float(day_ordinal(date)), poc, tolerance)
        rows.append(
            {
                "element": r["element"],
                "scan_date": date,
                "variance_days": round(variance, 1) if np.isfinite(variance) else np.nan,
                "poc": poc,
                "planned_poc": planned,
                "note": note,
            }
        )
    return pd.DataFrame(rows, columns=["element", "scan_date", "variance_days", "poc", "planned_poc", "note"])


def schedule_variance_png(variance_df: pd.DataFrame, path: Path, title: str | None = None) -> Path:
    """Elements x scan dates: days ahead (blue) or behind (red) the plan; colours saturate at +-30 days."""
    table = element_by_date(variance_df, "variance_days")
    values = table.to_numpy(dtype=float)
    fig, ax = _grid_figure(
        table,
        title or "Schedule variance (days)",
        "+ = ahead of the plan, \u2212 = behind; blank = not defined (see table)",
    )
    cmap = VARIANCE_CMAP.with_extremes(bad=BAND_COLOURS["none"])
    norm = TwoSlopeNorm(vcenter=0.0, vmin=-VARIANCE_CLIP, vmax=VARIANCE_CLIP)
    image = ax.imshow(
        np.ma.masked_invalid(np.clip(values, -VARIANCE_CLIP, VARIANCE_CLIP)),
        cmap=cmap,
        norm=norm,
        aspect="auto",
        interpolation="nearest",
    )
    colours = cmap(norm(np.clip(np.nan_to_num(values), -VARIANCE_CLIP, VARIANCE_CLIP)))
    _cell_texts(
        ax, values, colours, lambda v: "\u2013" if not np.isfinite(v) else (f"{v:+.0f}" if round(v) != 0 else "0")
    )
    W, H = fig.get_size_inches()
    n_el, n_d = table.shape
    cax = fig.add_axes([(_LEFT + n_d * _CELL_W + 0.35) / W, _BOTTOM / H, 0.22 / W, n_el * _CELL_H / H])
    bar = fig.colorbar(image, cax=cax, extend="both")
    bar.set_label("days (+ ahead / \u2212 behind)", fontsize=10)
    return write_png(fig, path)


# ----------------------------------------------------------------------------------------- plan vs actual


def plan_vs_actual_png(poc_df: pd.DataFrame, date: str, path: Path) -> Path:
    """One scan date: as-built POC bars coloured by status, with the planned POC as a black tick per element."""
    day = poc_df[poc_df["scan_date"].map(lambda d: str(d)[:10]) == str(date)[:10]].copy()
    day["status"] = element_status(day)
    elements = list(dict.fromkeys(day["element"]))
    day = day.set_index("element").reindex(elements)
    n = len(elements)
    w, h = bars_size(n)
    fig = figure(w, h)
    H = h / DPI
    ax = fig.add_axes([2.3 * DPI / w, 0.75 / H, 0.55, (max(n, 3) * 0.42) / H * (n / max(n, 3))])
    fig.text(
        0.5,
        1 - 0.3 / H,
        f"Plan vs as-built on {date_labels([date])[0]}/{str(date)[:4]}",
        ha="center",
        va="center",
        fontsize=13,
        weight="bold",
    )
    y = np.arange(n)
    built = np.nan_to_num(day["poc"].to_numpy(dtype=float))
    planned = day["planned_poc"].to_numpy(dtype=float) if "planned_poc" in day else np.full(n, np.nan)
    colours = [STATUS_COLOURS.get(s, "#424242") for s in day["status"]]
    ax.barh(y, 100, color="#f5f5f5", height=0.7, edgecolor="#e0e0e0")
    ax.barh(y, built, color=colours, height=0.7)
    has_plan = np.isfinite(planned)
    ax.scatter(planned[has_plan], y[has_plan], marker="|", s=600, linewidths=3, color="black", zorder=3)
    for yi, b, p in zip(y, built, planned):
        text = f"{b:.0f}%" + (f"  (plan {p:.0f}%)" if np.isfinite(p) else "  (no plan)")
        ax.text(101.5, yi, text, va="center", fontsize=9)
    ax.set_yticks(y)
    ax.set_yticklabels([_short(e) for e in elements], fontsize=10)
    ax.set_ylim(n - 0.5, -0.5)
    ax.set_xlim(0, 100)
    ax.set_xlabel("POC (%)", fontsize=10)
    for spine in ("top", "right"):
        ax.spines[spine].set_visible(False)
    handles = [Patch(facecolor=STATUS_COLOURS[s], label=STATUS_LABELS[s]) for s in STATUS_COLOURS]
    handles.append(
        Line2D(
            [], [], marker="|", color="black", linestyle="none", markersize=14, markeredgewidth=3, label="planned POC"
        )
    )
    fig.legend(
        handles=handles, loc="lower center", ncol=len(handles), fontsize=9, frameon=False, bbox_to_anchor=(0.5, 0.0)
    )
    return write_png(fig, path)
