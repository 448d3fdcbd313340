"""What the Dagster assets attach as metadata, so ops staff see tables and pictures in the UI.

Dagster-side: the report layer itself never imports dagster. Dagster's UI renders ``MetadataValue.md`` as markdown,
and markdown images with ``data:`` URIs show inline; that is how the heat map and the S-curve appear on the
roll-up asset without any file server.
"""

from __future__ import annotations

import base64
from collections.abc import Mapping
from pathlib import Path

import pandas as pd
from dagster import MetadataValue, TableColumn, TableRecord, TableSchema

from ..method.transforms import parse_matrix
from ..report.plots import CLOSE_ENOUGH, UNACCEPTABLE, element_by_date

POC_COLUMNS = ("element", "scan_date", "poc", "poc_raw", "planned_poc", "difference", "detected", "status")


def _column_type(series: pd.Series) -> str:
    if pd.api.types.is_bool_dtype(series):
        return "bool"
    if pd.api.types.is_integer_dtype(series):
        return "int"
    if pd.api.types.is_float_dtype(series):
        return "float"
    return "string"


def _cell(value, kind: str):
    if value is None or (not isinstance(value, str) and pd.isna(value)):
        return None
    if kind == "bool":
        return bool(value)
    if kind == "int":
        return int(value)
    if kind == "float":
        return float(value)
    return str(value)


def table_metadata(df: pd.DataFrame, columns: tuple[str, ...] | None = None) -> MetadataValue:
    """A DataFrame as ``MetadataValue.table`` (NaN -> null)."""
    cols = [c for c in (columns or tuple(df.columns)) if c in df.columns]
    kinds = {c: _column_type(df[c]) for c in cols}
    schema = TableSchema(columns=[TableColumn(c, kinds[c]) for c in cols])
    records = [
        TableRecord({c: _cell(v, kinds[c]) for c, v in zip(cols, row)})
        for row in df[cols].itertuples(index=False, name=None)
    ]
    return MetadataValue.table(records, schema)


def image_markdown(png: Path | bytes, alt: str) -> MetadataValue:
    data = png if isinstance(png, bytes) else Path(png).read_bytes()
    return MetadataValue.md(f"![{alt}](data:image/png;base64,{base64.b64encode(data).decode('ascii')})")


def _markdown_grid(table: pd.DataFrame, signed: bool = False) -> str:
    """Element x date as a markdown table (dates as MM-DD, unknown cells as a dash)."""

    def cell(v):
        if pd.isna(v):
            return "\u2013"
        return f"{v:+.0f}" if signed and round(v) != 0 else f"{v:.0f}"

    shown = table.apply(lambda col: col.map(cell)).rename(columns=lambda c: str(c)[5:])
    return shown.rename_axis("element").to_markdown(colalign=("left",) + ("right",) * len(shown.columns))


def dagster_metadata(poc_df: pd.DataFrame, heat_map_png_path: Path | bytes, s_curve_png_path: Path | bytes) -> dict:
    """Metadata for the roll-up asset: the POC table (table), element x date POC (markdown, like Table 5.5),
    the heat map and the S-curve (markdown images), and headline numbers."""
    poc = poc_df
    meta = {
        "poc_table": table_metadata(poc, POC_COLUMNS),
        "poc_by_date": MetadataValue.md(_markdown_grid(element_by_date(poc, "poc"))),
        "heat_map": image_markdown(heat_map_png_path, "POC heat map"),
        "s_curve": image_markdown(s_curve_png_path, "S-curve"),
        "elements": MetadataValue.int(int(poc["element"].nunique())),
        "scan_dates": MetadataValue.int(int(poc["scan_date"].nunique())),
    }
    if "difference" in poc and poc["difference"].notna().any():
        d = poc["difference"].dropna()
        meta["difference_mean_abs"] = MetadataValue.float(float(d.abs().mean()))
        meta["cells_beyond_5"] = MetadataValue.int(int((d.abs() > CLOSE_ENOUGH).sum()))
        meta["cells_beyond_10"] = MetadataValue.int(int((d.abs() > UNACCEPTABLE).sum()))
    return meta


def registration_metadata(row: Mapping) -> dict:
    """Metadata for one date's registration asset: RMSE, point counts, ICP figures, the transform."""
    meta = {}
    for key, kind in (
        ("rmse_m", "float"), ("points_in", "int"), ("points_near_design", "int"), ("points_matched", "int"),
        ("icp_iterations", "int"), ("icp_converged", "bool"), ("fine_translation_m", "float"),
        ("fine_rotation_deg", "float"), ("control_rmse_m", "float"),
    ):  # fmt: skip
        value = _cell(row.get(key), kind)
        if value is not None:
            meta[key] = {"float": MetadataValue.float, "int": MetadataValue.int, "bool": MetadataValue.bool}[kind](
                value
            )
    if row.get("transform"):
        try:
            m = parse_matrix(row["transform"])
            grid = pd.DataFrame(m).to_markdown(index=False, headers=[""] * 4, floatfmt=".6f")
            meta["transform"] = MetadataValue.md("Composite design → scan transform\n\n" + grid)
        except ValueError:
            pass
    return meta
