"""The asset factory: one asset group per project of the lake's landing area, thin glue over pipeline.py.

Per project ``p`` (key prefix and group ``p`` with hyphens as underscores):

    unpartitioned  design_elements, schedule, precedence, registration_settings   (one step: the project folder
                   is read and validated once, by io.load_project)
                   virtual_cloud                                                  (step 1)
    per scan date  as_built_cloud -> registration -> registered_cloud             (ingest; steps 2-4)
                                               \\-> segments -> raw_poc           (steps 5-6)
    roll-ups       poc_table (rules + plan, Tables 5.5/5.6), registration_table (Table 5.3)

Every step reads its inputs from the lake and writes its output there as Parquet (through the
LakeResource: no step builds a path), with key-value metadata naming what produced it, and appends one
lineage row. So steps run alike in one process (CLI) or one process per step (the UI's multiprocess
executor). The roll-ups read the dates whose upstream file exists, so a failed or missing date does not
block them; they refresh by an automation condition whenever a date lands.
"""

import contextlib
import dataclasses
import datetime as dt
import functools
import hashlib
from pathlib import Path

import dagster as dg
import numpy as np
import pandas as pd
from dagster import AssetExecutionContext

from .. import __version__
from .. import stages as pipeline
from ..errors import PipelineError
from ..io.lake import Lake, Provenance, StoredAsset, Written, to_json
from ..io.project import load_project
from ..io.scans import list_epochs
from ..report.text import element_date_text
from . import codec
from .metadata import POC_COLUMNS, registration_metadata, table_metadata
from .partitions import dagster_name, scan_dates
from .resources import LakeResource, PipelineSettings

INPUT_ASSETS = ("design_elements", "schedule", "precedence", "registration_settings")
DESIGN_ASSETS = INPUT_ASSETS + ("virtual_cloud",)  # unpartitioned, upstream of every date
DATE_ASSETS = ("as_built_cloud", "registration", "registered_cloud", "segments", "raw_poc")
ROLLUP_ASSETS = ("poc_table", "registration_table", "progress_report")
KINDS = {"parquet"}


@functools.cache
def code_version() -> str:
    """progress_pipeline's version plus a hash of the package's Python sources."""
    package = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        h.update(path.relative_to(package).as_posix().encode())
        h.update(path.read_bytes())
    return f"{__version__}+{h.hexdigest()[:12]}"


@dataclasses.dataclass(frozen=True)
class ProjectAssets:
    """A project's asset definitions and the key sets the sensor, jobs and runner select from."""

    project: str
    prefix: str
    partitions_def: dg.DynamicPartitionsDefinition
    assets: tuple[dg.AssetsDefinition, ...]

    def key(self, name: str) -> dg.AssetKey:
        return dg.AssetKey([self.prefix, name])

    @property
    def design_keys(self) -> list[dg.AssetKey]:
        return [self.key(n) for n in DESIGN_ASSETS]

    @property
    def date_keys(self) -> list[dg.AssetKey]:
        return [self.key(n) for n in DATE_ASSETS]

    @property
    def rollup_keys(self) -> list[dg.AssetKey]:
        return [self.key(n) for n in ROLLUP_ASSETS]


@contextlib.contextmanager
def one_line_failures():
    """An input the pipeline cannot process fails the step with its one-line reason (no stack trace to read)."""
    try:
        yield
    except PipelineError as err:
        raise dg.Failure(
            description=str(err), metadata={"where": err.where or "", "problem": err.problem}, allow_retries=False
        ) from None


class Step:
    """One materialization: reads through the lake (recording inputs), writes output + lineage row."""

    def __init__(self, context, lake: Lake, project: str, prefix: str, partition: str | None = None):
        self.context = context
        self.lake = lake
        self.project = project
        self.prefix = prefix
        self.partition = partition
        self.provenance = Provenance()
        self.parameters: dict = {}

    @property
    def landing(self) -> Path:
        return self.lake.landing_dir(self.project)

    def read(self, asset: str, partition: str | None = None) -> StoredAsset:
        stored = self.lake.read_asset(self.lake.asset_rel(self.project, asset, partition))
        self.provenance.add_input(stored)
        if not self.parameters:  # a step that reads no settings runs under those of its inputs
            self.parameters = stored.provenance.get("parameters") or {}
        return stored

    def settings(self) -> codec.Settings:
        stored = self.read("registration_settings")
        self.parameters = stored.data["config"]
        return codec.settings_from(stored)

    # The stored inputs of a date's steps, decoded (reading records them as inputs of this materialization).
    def virtual_cloud(self):
        return codec.virtual_cloud_from(self.read("virtual_cloud"))

    def registration(self):
        return codec.registration_from(self.read("registration", self.partition))

    def as_built(self):
        return codec.as_built_from(self.read("as_built_cloud", self.partition))

    def segments(self):
        return codec.segments_from(self.read("segments", self.partition))

    def design_elements(self):
        return codec.design_elements_from(self.read("design_elements"), self.lake.root)

    def source(self, path: Path) -> tuple[str, str]:
        rel, sha = self.lake.hash_source(path)
        self.provenance.add_source(rel, sha)
        return rel, sha

    def write(self, asset: str, table, data: dict | None = None, partition: str | None = None) -> Written:
        partition = self.partition if partition is None else partition
        cv = code_version()
        key = f"{self.prefix}/{asset}"
        versions = sorted(self.provenance.code_versions | {cv})
        provenance = {
            "asset_key": key,
            "project": self.project,
            "asset": asset,
            "partition": partition,
            "run_id": self.context.run.run_id,
            "code_version": cv,
            "parameters": self.parameters,
            "inputs": self.provenance.inputs,
            "sources": self.provenance.sources,
            "code_versions": versions,
            "written_at": dt.datetime.now(dt.timezone.utc).isoformat(),
        }
        written = self.lake.write_asset(self.lake.asset_rel(self.project, asset, partition), table, provenance, data)
        sources = sorted(self.provenance.sources.items())
        self.lake.append_lineage(
            {
                "asset_key": key,
                "project": self.project,
                "asset": asset,
                "partition": partition,
                "run_id": self.context.run.run_id,
                "code_version": cv,
                "parameters": to_json(self.parameters),
                "input_files": list(self.provenance.inputs),
                "input_hashes": list(self.provenance.inputs.values()),
                "source_files": [f for f, _ in sources],
                "source_hashes": [h for _, h in sources],
                "upstream_code_versions": versions,
                "output_file": written.rel,
                "output_hash": written.sha256,
                "output_rows": written.rows,
            }
        )
        return written

    def file_metadata(self, written: Written) -> dict:
        return {
            "path": dg.MetadataValue.path(str(self.lake.abspath(written.rel))),
            "sha256": written.sha256,
            "rows": dg.MetadataValue.int(written.rows),
            "code_version": code_version(),
        }


# ------------------------------------------------------------------------------------------ metadata


def _picture_metadata(poc: pd.DataFrame, view) -> dict:
    """Heat map and S-curve as images in the UI (rendered in a scratch folder, embedded in the metadata)."""
    if poc.empty:
        return {}
    import tempfile

    from ..report import element_table, plots
    from .metadata import dagster_metadata

    table = element_table(poc, view.schedule)
    weights = plots.element_weights(view.elements, by="area")
    with tempfile.TemporaryDirectory() as scratch:
        heat_map = plots.heat_map_png(table, Path(scratch) / "heat_map.png")
        s_curve = plots.s_curve_png(
            table, weights, Path(scratch) / "s_curve.png", schedule=view.schedule, weights_label="design surface area"
        )
        return dagster_metadata(table, heat_map.read_bytes(), s_curve.read_bytes())


def _matrix_md(values) -> dg.MetadataValue:
    m = np.asarray(values, dtype=np.float64).reshape(4, 4)
    return dg.MetadataValue.md("```\n" + "\n".join(" ".join(f"{v:14.6f}" for v in row) for row in m) + "\n```")


def _element_by_date_md(poc: pd.DataFrame, column: str, title: str, signed: bool = False) -> dg.MetadataValue:
    if poc.empty:
        return dg.MetadataValue.md(f"{title}: no scan date yet")
    return dg.MetadataValue.md("```\n" + element_date_text(poc, column, title, signed=signed) + "\n```")


# -------------------------------------------------------------------------------------------- factory


def rollup_condition(partitioned: list[dg.AssetKey]) -> dg.AutomationCondition:
    """Refresh when any dependency (a date's partition included) has updated since the roll-up was last
    requested, once nothing upstream is in progress; never wait for missing or failed date partitions
    (AutomationCondition.eager() would: its ~any_deps_missing sees every unmaterialized date)."""
    AC = dg.AutomationCondition
    return (
        AC.any_deps_updated().since_last_handled()
        & ~AC.any_deps_missing().ignore(dg.AssetSelection.assets(*partitioned))
        & ~AC.any_deps_in_progress()
        & ~AC.in_progress()
    ).with_label("refresh when a date lands")


def project_assets(project: str) -> ProjectAssets:
    """The asset definitions of one landing project (``project`` is its landing folder name)."""
    prefix = dagster_name(project)
    parts = scan_dates(project)
    cv = code_version()

    def key(name: str) -> dg.AssetKey:
        return dg.AssetKey([prefix, name])

    common = dict(group_name=prefix, code_version=cv, kinds=KINDS)
    dated = dict(partitions_def=parts, **common)

    # ------------------------------------------------------------------ project inputs (one validated read)

    @dg.multi_asset(
        name=f"{prefix}__project_inputs",
        specs=[
            dg.AssetSpec(
                key("design_elements"),
                description="Design meshes per element (metres, design frame), names, areas, file hashes.",
                **common,
            ),
            dg.AssetSpec(
                key("schedule"), description="The schedule: planned (as-planned) POC per element and date.", **common
            ),
            dg.AssetSpec(key("precedence"), description="Predecessor -> successor pairs, validated acyclic.", **common),
            dg.AssetSpec(
                key("registration_settings"),
                description="The configuration in force (method, thresholds), frame origins, coarse transform and control-point residuals.",
                **common,
            ),
        ],
        can_subset=False,
    )
    def project_inputs(context: AssetExecutionContext, lake: LakeResource, pipeline_settings: PipelineSettings):
        step = Step(context, lake.lake, project, prefix)
        with one_line_failures():
            proj = load_project(step.landing)
            if proj.config.name != project:
                raise PipelineError(
                    proj.files["project.toml"], f"name '{proj.config.name}' differs from its landing folder '{project}'"
                )
            pipeline.method_module(pipeline_settings.method or None, proj.config)  # unknown method: one-line error
            config = dataclasses.replace(proj.config, method=pipeline_settings.method or proj.config.method)
            coarse = pipeline.coarse_registration(proj)
        hashes = {str(path): step.source(path) for path in proj.files.values()}
        step.parameters = codec.config_to_dict(config)

        table, data = codec.design_elements_table(proj, lambda p: hashes[str(p)])
        w = step.write("design_elements", table, data)
        df = table.drop_columns(["vertices", "faces"]).to_pandas()
        yield dg.MaterializeResult(
            asset_key=key("design_elements"),
            metadata={**step.file_metadata(w), "elements": table_metadata(df), "element_count": len(df)},
        )

        w = step.write("schedule", codec.schedule_table(proj.schedule))
        sched = proj.schedule.assign(date=proj.schedule["date"].astype(str))
        yield dg.MaterializeResult(
            asset_key=key("schedule"), metadata={**step.file_metadata(w), "schedule": table_metadata(sched)}
        )

        w = step.write("precedence", codec.precedence_table(proj.precedence))
        prec = pd.DataFrame(proj.precedence, columns=["predecessor", "successor"])
        yield dg.MaterializeResult(
            asset_key=key("precedence"),
            metadata={**step.file_metadata(w), "edges": len(prec), "acyclic": True, "precedence": table_metadata(prec)},
        )

        table, data = codec.settings_table(proj, config, coarse)
        w = step.write("registration_settings", table, data)
        meta = {
            **step.file_metadata(w),
            "method": config.method,
            "coarse": config.registration.coarse,
            "parameters": dg.MetadataValue.json(step.parameters),
            "coarse_transform": _matrix_md(data["coarse_transform"]),
        }
        for name, value in coarse.figures.items():  # coarse = auto: how far to trust the pose found
            meta[f"auto_{name}"] = float(value)
        if data["control_rmse_m"] is not None:
            meta["control_rmse_m"] = float(data["control_rmse_m"])
            meta["control_points"] = table_metadata(table.to_pandas())
        yield dg.MaterializeResult(asset_key=key("registration_settings"), metadata=meta)

    # --------------------------------------------------------------------------------- step 1: virtual cloud

    @dg.asset(
        key=key("virtual_cloud"),
        deps=[key("design_elements"), key("registration_settings")],
        description="The labelled virtual point cloud: design surfaces sampled at the configured spacing (design frame).",
        **common,
    )
    def virtual_cloud(context: AssetExecutionContext, lake: LakeResource) -> dg.MaterializeResult:
        step = Step(context, lake.lake, project, prefix)
        with one_line_failures():
            settings = step.settings()
            elements = step.design_elements()
            virtual = pipeline.build_virtual_cloud(codec.project_view(step.landing, settings, elements))
        table, data = codec.virtual_cloud_table(virtual)
        w = step.write("virtual_cloud", table, data)
        counts = pd.DataFrame(
            {"element": list(virtual.names), "points": np.bincount(virtual.labels, minlength=len(virtual.names))}
        )
        return dg.MaterializeResult(
            metadata={
                **step.file_metadata(w),
                "points": dg.MetadataValue.int(len(virtual.points)),
                "spacing_m": settings.config.sampling.spacing,
                "points_per_element": table_metadata(counts),
            }
        )

    # ------------------------------------------------------------------------------------------ per date

    def dated_step(context: AssetExecutionContext, lake: LakeResource) -> tuple[Step, str]:
        """The materialization of one scan date's partition, and the date."""
        return Step(context, lake.lake, project, prefix, context.partition_key), context.partition_key

    @dg.asset(
        key=key("as_built_cloud"),
        deps=[key("virtual_cloud"), key("registration_settings")],
        description="The date's scan: passes merged, in metres relative to the scan origin, cropped to the design's surroundings.",
        **dated,
    )
    def as_built_cloud(context: AssetExecutionContext, lake: LakeResource) -> dg.MaterializeResult:
        step, date = dated_step(context, lake)
        with one_line_failures():
            settings = step.settings()
            virtual = step.virtual_cloud()
            epochs = [e for e in list_epochs(step.lake.scans_dir(project)) if e.key == date]
            if not epochs:
                raise PipelineError(
                    step.lake.scans_dir(project),
                    f"no scan file for {date} (YYYY-MM-DD[_anything].las|.laz|.txt|.xyz|.csv)",
                )
            files = pd.DataFrame(
                [(p.name, *step.source(p)) for p in epochs[0].files], columns=["file", "lake_path", "sha256"]
            )
            scan = pipeline.ingest(
                codec.project_view(step.landing, settings, epochs=epochs), epochs[0], virtual, settings.coarse
            )
        table, data = codec.as_built_table(scan)
        w = step.write("as_built_cloud", table, data)
        return dg.MaterializeResult(
            metadata={
                **step.file_metadata(w),
                "points_read": dg.MetadataValue.int(scan.points_read),
                "points_kept": dg.MetadataValue.int(len(scan.points)),
                "passes": len(files),
                "scan_files": table_metadata(files),
            }
        )

    @dg.asset(
        key=key("registration"),
        deps=[key("as_built_cloud"), key("virtual_cloud"), key("registration_settings")],
        description="Fine registration of the date: composite transform, RMSE, match counts (report Table 5.3).",
        **dated,
    )
    def registration(context: AssetExecutionContext, lake: LakeResource) -> dg.MaterializeResult:
        step, date = dated_step(context, lake)
        with one_line_failures():
            settings = step.settings()
            virtual = step.virtual_cloud()
            scan = step.as_built()
            method = pipeline.method_module(None, settings.config)
            reg = pipeline.register_epoch(method, virtual, scan.points, settings.coarse, settings.config, date)
            row = pipeline.registration_row(scan, reg, settings.coarse)
        table, data = codec.registration_table(reg, row)
        w = step.write("registration", table, data)
        return dg.MaterializeResult(
            metadata={**step.file_metadata(w), **registration_metadata(row), "method": settings.config.method}
        )

    @dg.asset(
        key=key("registered_cloud"),
        deps=[key("registration"), key("virtual_cloud")],
        description="The labelled virtual cloud moved into the scan frame by the date's composite transform.",
        **dated,
    )
    def registered_cloud(context: AssetExecutionContext, lake: LakeResource) -> dg.MaterializeResult:
        step, _date = dated_step(context, lake)
        with one_line_failures():
            virtual = step.virtual_cloud()
            moved = codec.registered_cloud(virtual, step.registration())
        table, data = codec.virtual_cloud_table(moved)
        w = step.write("registered_cloud", table, {**data, "frame": "scan"})
        return dg.MaterializeResult(
            metadata={**step.file_metadata(w), "points": dg.MetadataValue.int(len(moved.points))}
        )

    @dg.asset(
        key=key("segments"),
        deps=[key("registration"), key("as_built_cloud"), key("virtual_cloud"), key("registration_settings")],
        description="Per-element fragments of the date (scan frame), labelled.",
        **dated,
    )
    def segments(context: AssetExecutionContext, lake: LakeResource) -> dg.MaterializeResult:
        step, _date = dated_step(context, lake)
        with one_line_failures():
            settings = step.settings()
            virtual = step.virtual_cloud()
            reg = step.registration()
            scan = step.as_built()
            method = pipeline.method_module(None, settings.config)
            seg = pipeline.segment_epoch(method, virtual, reg, settings.config, scan.points)
        table, data = codec.segments_table(seg, virtual.names)
        w = step.write("segments", table, data)
        counts = pd.DataFrame(
            {"element": list(virtual.names), "points": np.bincount(seg.labels, minlength=len(virtual.names))}
        )
        return dg.MaterializeResult(
            metadata={
                **step.file_metadata(w),
                "points": dg.MetadataValue.int(len(seg.points)),
                "points_per_element": table_metadata(counts),
            }
        )

    @dg.asset(
        key=key("raw_poc"),
        deps=[
            key("segments"),
            key("registration"),
            key("as_built_cloud"),
            key("virtual_cloud"),
            key("design_elements"),
            key("registration_settings"),
        ],
        description="The day's own POC per element (before the rules across dates).",
        **dated,
    )
    def raw_poc(context: AssetExecutionContext, lake: LakeResource) -> dg.MaterializeResult:
        step, date = dated_step(context, lake)
        with one_line_failures():
            settings = step.settings()
            virtual = step.virtual_cloud()
            reg = step.registration()
            scan = step.as_built()
            seg = step.segments()
            elements = step.design_elements()
            method = pipeline.method_module(None, settings.config)
            meshes = pipeline.design_meshes(codec.project_view(step.landing, settings, elements))
            results = pipeline.measure_epoch(method, virtual, reg, seg, settings.config, scan.points, meshes)
            raw = pipeline.raw_rows(date, results)
        w = step.write("raw_poc", codec.frame_table(raw))
        shown = [c for c in ("element", "poc_raw", "detected", "status", "confidence") if c in raw.columns]
        return dg.MaterializeResult(
            metadata={
                **step.file_metadata(w),
                "detected": int(raw["detected"].sum()),
                "elements": len(raw),
                "raw_poc": table_metadata(raw, shown),
            }
        )

    # ------------------------------------------------------------------------------------------ roll-ups

    def _dates(context, lake: Lake, asset: str) -> tuple[list[str], list[str]]:
        registered = sorted(context.instance.get_dynamic_partitions(parts.name))
        present = set(lake.asset_partitions(project, asset))
        return [d for d in registered if d in present], [d for d in registered if d not in present]

    @dg.asset(
        key=key("poc_table"),
        deps=[key("raw_poc"), key("design_elements"), key("schedule"), key("precedence"), key("registration_settings")],
        automation_condition=rollup_condition([key("raw_poc")]),
        description="POC per element and scan date after the rules (never decreasing, precedence, not detected keeps its value), with planned POC and the difference (report Tables 5.5, 5.6). Covers every date whose raw POC is in the lake.",
        **common,
    )
    def poc_table(context: AssetExecutionContext, lake: LakeResource) -> dg.MaterializeResult:
        step = Step(context, lake.lake, project, prefix)
        with one_line_failures():
            settings = step.settings()
            dates, missing = _dates(context, step.lake, "raw_poc")
            elements = step.design_elements()
            view = codec.project_view(
                step.landing,
                settings,
                elements,
                codec.schedule_from(step.read("schedule")),
                codec.precedence_from(step.read("precedence")),
            )
            if dates:
                raw = pd.concat([step.read("raw_poc", d).to_pandas() for d in dates], ignore_index=True)
                poc = pipeline.roll_up(raw, view)
            else:
                poc = pd.DataFrame({c: pd.Series([], dtype=object) for c in POC_COLUMNS})
        w = step.write("poc_table", codec.frame_table(poc), {"dates": dates, "dates_missing": missing})
        return dg.MaterializeResult(
            metadata={
                **_picture_metadata(poc, view),
                **step.file_metadata(w),
                "dates": len(dates),
                "dates_included": ", ".join(dates) or "none",
                "dates_missing": ", ".join(missing) or "none",
                "table_5_5_as_built": _element_by_date_md(poc, "poc", "As-built POC (%)  [report Table 5.5]"),
                "table_5_6_difference": _element_by_date_md(
                    poc, "difference", "As-built - as-planned (%)  [Table 5.6]", signed=True
                ),
                "poc_table": table_metadata(
                    poc, POC_COLUMNS
                ),  # the rolled-up table itself (the pictures' is the report's element table)
            }
        )

    @dg.asset(
        key=key("registration_table"),
        deps=[key("registration")],
        automation_condition=rollup_condition([key("registration")]),
        description="Registration per scan date: points in, matched, RMSE, ICP iterations, transform (report Table 5.3).",
        **common,
    )
    def registration_table(context: AssetExecutionContext, lake: LakeResource) -> dg.MaterializeResult:
        step = Step(context, lake.lake, project, prefix)
        with one_line_failures():
            dates, missing = _dates(context, step.lake, "registration")
            rows = [step.read("registration", d).data["row"] for d in dates]
            table = (
                pd.DataFrame(rows)
                if rows
                else pd.DataFrame(
                    {c: pd.Series([], dtype=object) for c in ("scan_date", "points_in", "points_matched", "rmse_m")}
                )
            )
        w = step.write("registration_table", codec.frame_table(table), {"dates": dates, "dates_missing": missing})
        shown = [
            c
            for c in ("scan_date", "points_in", "points_matched", "rmse_m", "icp_iterations", "control_rmse_m")
            if c in table.columns
        ]
        return dg.MaterializeResult(
            metadata={
                **step.file_metadata(w),
                "dates": len(dates),
                "dates_missing": ", ".join(missing) or "none",
                "table_5_3": table_metadata(table, shown),
            }
        )

    @dg.asset(
        key=key("progress_report"),
        deps=[key("poc_table"), key("registration_table")],
        automation_condition=dg.AutomationCondition.eager(),
        description="What ops staff open: heat map, difference map, S-curve, schedule variance and one HTML page per scan date with an index (report/index.html under <lake>/reports/<project>/).",
        **common,
    )
    def progress_report(context: AssetExecutionContext, lake: LakeResource) -> dg.MaterializeResult:
        from ..report import write_reports

        step = Step(context, lake.lake, project, prefix)
        with one_line_failures():
            settings = step.settings()
            elements = step.design_elements()
            view = codec.project_view(
                step.landing,
                settings,
                elements,
                codec.schedule_from(step.read("schedule")),
                codec.precedence_from(step.read("precedence")),
            )
            result = pipeline.ProjectResult(
                poc=step.read("poc_table").to_pandas(),
                registration=step.read("registration_table").to_pandas(),
                epochs=[],
            )
            if result.poc.empty:
                return dg.MaterializeResult(metadata={"dates": 0})
            files = write_reports(result, view, step.lake.report_dir(project))  # no per-date clouds here (run --export)
        listing = pd.DataFrame(
            [
                {"name": name, "file": step.lake.relpath(Path(path)), "sha256": step.lake.hash_source(Path(path))[1]}
                for name, path in sorted(files.items())
            ]
        )
        w = step.write(
            "progress_report", codec.frame_table(listing), {"index": step.lake.relpath(Path(files["index"]))}
        )
        return dg.MaterializeResult(
            metadata={
                **step.file_metadata(w),
                "index": dg.MetadataValue.path(str(files["index"])),
                "files": len(files),
                "dates": int(result.poc["scan_date"].nunique()),
            }
        )

    return ProjectAssets(
        project=project,
        prefix=prefix,
        partitions_def=parts,
        assets=(
            project_inputs,
            virtual_cloud,
            as_built_cloud,
            registration,
            registered_cloud,
            segments,
            raw_poc,
            poc_table,
            registration_table,
            progress_report,
        ),
    )
