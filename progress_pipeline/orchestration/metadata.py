"""What the Dagster assets attach as metadata, so ops staff see tables and pictures in the UI.

Dagster-side: the report layer itself never imports dagster. Dagster's UI renders ``MetadataValue.md`` as markdown,
and markdown images with ``data:`` URIs show inline; that is how the heat map, the difference map and the S-curve
lead the roll-up asset's page without any file server. ``COLUMN_SCHEMAS`` are the stored tables' columns, shown
on the asset definitions.
"""

from __future__ import annotations

import base64
from collections.abc import Mapping
from pathlib import Path

import pandas as pd
from dagster import MetadataValue, TableColumn, TableRecord, TableSchema

from ..method.transforms import parse_matrix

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


PICTURES = {
    "heat_map": "POC heat map",
    "difference_map": "as-built - planned, bands 5 / 10 points",
    "s_curve": "S-curve",
}


def dagster_metadata(
    poc_df: pd.DataFrame,
    heat_map: Path | bytes,
    difference_map: Path | bytes,
    s_curve: Path | bytes,
    links: Mapping[str, str] | None = None,
) -> dict:
    """The roll-up's leading metadata, in the order the UI shows it: the heat map, the difference map and the
    S-curve, the compact element x date POC grid (like Table 5.5), then headline numbers.

    The UI renders a markdown value inline only under 1,000 characters: with ``links`` (picture name -> URL, the
    report server of ``progress-pipeline ui``) each picture is a short image link shown in place, and the
    pictures also follow embedded (``data:`` URIs, one click away, needing no server); without, embedded only."""
    from ..report.plots import CLOSE_ENOUGH, UNACCEPTABLE, element_by_date  # matplotlib: not at definitions load

    poc = poc_df
    pngs = {"heat_map": heat_map, "difference_map": difference_map, "s_curve": s_curve}
    if links:
        meta = {name: MetadataValue.md(f"![{PICTURES[name]}]({links[name]})") for name in PICTURES}
    else:
        meta = {name: image_markdown(pngs[name], PICTURES[name]) for name in PICTURES}
    meta["poc_by_date"] = MetadataValue.md(_markdown_grid(element_by_date(poc, "poc")))
    meta["elements"] = MetadataValue.int(int(poc["element"].nunique()))
    meta["scan_dates"] = MetadataValue.int(int(poc["scan_date"].nunique()))
    if "difference" in poc and poc["difference"].notna().any():
        d = poc["difference"].dropna()
        meta["difference_mean_abs"] = MetadataValue.float(round(float(d.abs().mean()), 2))
        meta["cells_beyond_5"] = MetadataValue.int(int((d.abs() > CLOSE_ENOUGH).sum()))
        meta["cells_beyond_10"] = MetadataValue.int(int((d.abs() > UNACCEPTABLE).sum()))
    if links:
        embedded = "\n\n".join(image_markdown(pngs[n], PICTURES[n]).value for n in PICTURES)
        meta["pictures_embedded"] = MetadataValue.md(embedded)
    return meta


def _schema(*columns: tuple[str, str, str]) -> TableSchema:
    return TableSchema(columns=[TableColumn(name, kind, description) for name, kind, description in columns])


_DATE = ("scan_date", "string", "ISO date of the scan epoch (the partition)")
# The stored tables' columns (asset definitions' dagster/column_schema; more columns may follow).
COLUMN_SCHEMAS = {
    "poc_table": _schema(
        ("element", "string", "design element (file stem of its mesh)"),
        _DATE,
        ("poc", "float", "% complete after the rules across dates; empty: unknown (occluded before seen, in forms)"),
        ("poc_raw", "float", "the day's own measurement; empty when not detected"),
        ("planned_poc", "float", "% the schedule plans on that date; empty before its first date"),
        ("difference", "float", "poc - planned_poc (report Table 5.6)"),
        ("detected", "bool", "the element was found in the scan"),
        ("status", "string", "not-started | in-progress | complete | occluded | in-forms"),
        ("confidence", "float", "share of the element's measured faces seen (default method)"),
    ),
    "raw_poc": _schema(
        ("element", "string", "design element"),
        _DATE,
        ("poc_raw", "float", "the day's POC (eq. 4-1 or covered / seen area)"),
        ("detected", "bool", "the element was found in the scan"),
        ("status", "string", "not-started | in-progress | complete | occluded | in-forms"),
        ("confidence", "float", "share of the element's measured faces seen (default method)"),
    ),
    "registration_table": _schema(
        _DATE,
        ("points_in", "int", "as-built points read (report Table 5.3)"),
        ("points_matched", "int", "matched pairs within the match distance"),
        ("rmse_m", "float", "fine-registration RMSE, m"),
        ("icp_iterations", "int", "ICP iterations"),
        ("control_rmse_m", "float", "control-point RMSE of the coarse step, m"),
        ("transform", "string", "composite design -> scan 4x4, row-major"),
    ),
    "schedule": _schema(
        ("element", "string", "design element"),
        ("date", "string", "ISO date"),
        ("planned_poc", "float", "planned % complete on that date"),
    ),
    "precedence": _schema(
        ("predecessor", "string", "element that precedes"), ("successor", "string", "element that follows")
    ),
    "progress_report": _schema(
        ("name", "string", "what the file is (index, heat_map, a date's page ...)"),
        ("file", "string", "path in the lake"),
        ("sha256", "string", "content hash"),
    ),
    "owner_exports": _schema(
        ("name", "string", "progress_ifc, issues_bcf or schedule_update"),
        ("file", "string", "path in the lake"),
        ("sha256", "string", "content hash"),
    ),
}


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
    for key, value in row.items():  # the gate's evidence (method/local_search.judge)
        if key.startswith("gate_") and _cell(value, "float") is not None:
            meta[key] = MetadataValue.float(_cell(value, "float"))
    if row.get("transform"):
        try:
            m = parse_matrix(row["transform"])
            grid = pd.DataFrame(m).to_markdown(index=False, headers=[""] * 4, floatfmt=".6f")
            meta["transform"] = MetadataValue.md("Composite design → scan transform\n\n" + grid)
        except ValueError:
            pass
    return meta
