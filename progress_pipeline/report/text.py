"""The report's element x date tables as plain text (Tables 5.4-5.6 and 5.3), for the terminal and Dagster."""

from __future__ import annotations

import pandas as pd

from .plots import element_by_date


def format_table(table: pd.DataFrame, title: str, signed: bool = False) -> str:
    """An element x date table, dates as MM/DD as in the report, unknown cells as ``-``."""

    def cell(v) -> str:
        if pd.isna(v):
            return "-"
        return f"{v:+.0f}" if signed else f"{v:.0f}"

    dates = [str(c)[5:].replace("-", "/") for c in table.columns]
    width = max(len(str(i)) for i in table.index)
    lines = [title, " " * width + "".join(f"{d:>7}" for d in dates)]
    for name, row in table.iterrows():
        lines.append(f"{name:<{width}}" + "".join(f"{cell(v):>7}" for v in row))
    return "\n".join(lines)


def element_date_text(poc: pd.DataFrame, column: str, title: str, signed: bool = False) -> str:
    """One column of a POC table as an element x date text table."""
    return format_table(element_by_date(poc, column), title, signed=signed)


def result_text(poc: pd.DataFrame, registration: pd.DataFrame) -> str:
    """What ``run`` prints: as-built (Table 5.5), as-planned (5.4), the difference (5.6), registration (5.3)."""
    parts = [element_date_text(poc, "poc", "As-built POC (%)  [report Table 5.5]")]
    if poc["planned_poc"].notna().any():
        parts.append(element_date_text(poc, "planned_poc", "As-planned POC (%)  [Table 5.4]"))
        parts.append(element_date_text(poc, "difference", "As-built - as-planned (%)  [Table 5.6]", signed=True))
    lines = ["Registration  [Table 5.3]", f"{'scan date':<12}{'points in':>12}{'matched':>12}{'RMSE [m]':>10}"]
    for _, r in registration.iterrows():
        lines.append(f"{r.scan_date:<12}{r.points_in:>12,}{r.points_matched:>12,}{r.rmse_m:>10.3f}")
    parts.append("\n".join(lines))
    return "\n\n".join(parts)
