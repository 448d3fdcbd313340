"""The asset factory: one asset group per project of the lake's landing area, one asset per stage of
``stages.py`` — the only composition of the method. Per project ``p`` (key prefix and group ``p``, hyphens
as underscores):

    unpartitioned  design_elements, schedule, precedence, registration_settings   (one step: the project folder
                   is read and validated once, by io.load_project; step 2, the coarse transform, is in it)
                   virtual_cloud                                                  (step 1)
    per scan date  as_built_cloud -> registration -> registered_cloud             (ingest; steps 3-4)
                                               \\-> segments -> raw_poc           (steps 5-6)
    roll-ups       poc_table (steps 7-8, Tables 5.5/5.6), registration_table (Table 5.3), progress_report

Asset bodies only compute: their inputs arrive decoded and their values leave through the lake IO manager
(``io_manager.LakeIOManager``), which owns paths, Parquet, provenance and lineage. So steps run alike in one
process (the CLI, the daemon's in-process runs) or one process per step. The roll-ups read the dates whose
upstream file exists, so a failed or missing date does not block them; the roll-up sensor (``rollups.py``) runs
them once a project's date runs settle.
"""

import contextlib
import dataclasses
import functools
import hashlib
import os
from pathlib import Path

import dagster as dg
import numpy as np
import pandas as pd
from dagster import AssetExecutionContext

from .. import __version__, stages
from ..errors import PipelineError
from ..io._atomic import is_temp
from ..io.lake import LANDING, UI_PICTURES, check_partition, sha256_file, to_json
from ..io.project import load_project
from ..method import build_method
from . import checks, codec, quality
from .io_manager import PROJECT_KEY, Dated
from .metadata import COLUMN_SCHEMAS, POC_COLUMNS, dagster_metadata, registration_metadata, table_metadata
from .partitions import DATE_POOL, dagster_name, scan_dates
from .resources import LakeResource, PipelineSettings

INPUT_ASSETS = ("design_elements", "schedule", "precedence", "registration_settings")
DESIGN_ASSETS = (*INPUT_ASSETS, "virtual_cloud")  # unpartitioned, upstream of every date
DATE_ASSETS = ("as_built_cloud", "registration", "registered_cloud", "segments", "raw_poc", "labelled_cloud")
REPORT_ASSETS = ("labelled_cloud", "progress_report")  # what `run --no-report` leaves out
ROLLUP_ASSETS = ("poc_table", "registration_table", "progress_report", "owner_exports")
OWNER_EXPORTS_DIR = "exports"  # under the project's report folder of the lake
# What each asset is, as the UI's kind tags show it (every asset is stored as Parquet in the lake).
_CLOUDS = ("virtual_cloud", "as_built_cloud", "registered_cloud", "segments")
KINDS = {
    n: frozenset({"parquet", "numpy" if n in _CLOUDS else "pandas"})
    for n in DESIGN_ASSETS + DATE_ASSETS + ROLLUP_ASSETS
}
KINDS["design_elements"] = frozenset({"parquet", "stl"})
KINDS["labelled_cloud"] = frozenset({"laz", "png"})
KINDS["progress_report"] = frozenset({"html", "png", "parquet"})
KINDS["owner_exports"] = frozenset({"ifc", "bcf", "csv"})
DEFAULT_OWNERS = ("team:ops",)  # project.toml [monitoring] owners replaces it
REPORT_URL_ENV = "PROGRESS_PIPELINE_REPORT_URL"  # where <lake>/reports/ is served (progress-pipeline ui sets it)

_PACKAGE = Path(__file__).resolve().parents[1]
_CORE = ("config.py", "model.py", "errors.py", "stages.py", "io", "method", "orchestration/codec.py")
# What each asset's result depends on, beyond the core: editing the report or the tools stales nothing else.
CODE_OF = dict.fromkeys(DESIGN_ASSETS + DATE_ASSETS + ROLLUP_ASSETS, _CORE)
CODE_OF["progress_report"] = CODE_OF["labelled_cloud"] = CODE_OF["owner_exports"] = (*_CORE, "report")


@functools.cache
def code_version(parts: tuple[str, ...] = _CORE) -> str:
    """progress_pipeline's version plus a hash of the sources ``parts`` names (files or packages)."""
    h = hashlib.sha256()
    for part in parts:
        path = _PACKAGE / part
        for file in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            h.update(file.relative_to(_PACKAGE).as_posix().encode())
            h.update(file.read_bytes())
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


def _matrix_md(values) -> dg.MetadataValue:
    m = np.asarray(values, dtype=np.float64).reshape(4, 4)
    return dg.MetadataValue.md("```\n" + "\n".join(" ".join(f"{v:14.6f}" for v in row) for row in m) + "\n```")


def _text_md(poc: pd.DataFrame, column: str, title: str, signed: bool = False) -> dg.MetadataValue:
    if poc.empty:
        return dg.MetadataValue.md(f"{title}: no scan date yet")
    from ..report.text import element_date_text  # the report package (matplotlib): not at definitions load

    return dg.MetadataValue.md("```\n" + element_date_text(poc, column, title, signed=signed) + "\n```")


def _pictures(
    poc: pd.DataFrame, design: codec.DesignElements, schedule: pd.DataFrame, lake, project: str, report_url: str
) -> dict:
    """Heat map, difference map and S-curve for the UI, with the element x date grid after them: written to
    ``<lake>/reports/<project>/dagster/`` (served with the report by ``progress-pipeline ui``: shown in place
    when ``report_url`` is set) and embedded in the metadata."""
    if poc.empty:
        return {}
    from ..report import draw_headline_pictures, element_table

    out = lake.report_dir(project) / UI_PICTURES
    out.mkdir(parents=True, exist_ok=True)
    # recorded with their inputs' digests there: the report's progress_report copies them, not draws them again
    table = element_table(poc, schedule)
    rendered = draw_headline_pictures(table, design.elements, schedule, out)
    pngs, links = {}, {}
    for name, path in rendered.items():
        pngs[name] = path.read_bytes()
        version = hashlib.sha256(pngs[name]).hexdigest()[:8]  # a new picture is never an old cached one
        links[name] = f"{report_url.rstrip('/')}/{project}/{UI_PICTURES}/{path.name}?v={version}"
    return dagster_metadata(
        table, pngs["heat_map"], pngs["difference_map"], pngs["s_curve"], links if report_url else None
    )


def _column_schema(name: str) -> dict:
    schema = COLUMN_SCHEMAS.get(name)
    return {"dagster/column_schema": schema} if schema else {}


def _sources(lake, paths) -> dict[str, str]:
    """lake path -> sha256 of the landing files read (a file gone meanwhile is the step's one-line failure)."""
    try:
        return dict(lake.hash_source(Path(p)) for p in paths)
    except OSError as err:
        raise dg.Failure(description=str(PipelineError(err.filename, f"cannot read: {err.strerror or err}"))) from None


def design_key(config, coarse, design_origin, scan_origin, design_files) -> str:
    """What every date's result depends on besides its scans: the configuration in force (method override
    included), the coarse transform, both origins and the design files' hashes. Not the schedule or the
    precedence (only the roll-ups read them), nor the code version (Dagster shows code changes as stale)."""
    key = {
        "config": config.to_dict(),
        "coarse": np.asarray(coarse.transform, dtype=np.float64).ravel(),
        "origins": [np.asarray(design_origin, dtype=np.float64), np.asarray(scan_origin, dtype=np.float64)],
        "design": sorted(design_files),
    }
    return hashlib.sha256(to_json(key).encode()).hexdigest()[:16]


def current_dates(dated: Dated, settings: codec.Settings) -> tuple[list[str], list[str]]:
    """(dates computed under the current design key, the others): a roll-up never mixes per-date results of
    an earlier design or configuration with the current one; it lists those dates as stale."""
    if not settings.design_key:
        return list(dated), []
    stale = [d for d in dated if dated.versions.get(d, {}).get("design_key") != settings.design_key]
    return [d for d in dated if d not in stale], stale


def _versions_md(versions: dict) -> dg.MetadataValue:
    """Which version of each date a roll-up used: file hash, run, design key."""
    rows = [
        f"| {d} | `{v['sha256'][:12]}` | `{(v.get('run_id') or '-')[:8]}` | `{v.get('design_key') or '-'}` |"
        for d, v in versions.items()
    ]
    return dg.MetadataValue.md("\n".join(["| date | sha256 | run | design key |", "|---|---|---|---|", *rows]))


def retire_if_scans_changed(lake, project: str, date: str, sources: dict[str, str]) -> None:
    """A date whose scans changed since its outputs were computed (a pass replaced, added or withdrawn) has
    those outputs retired to the archive before it runs again: if the new run fails, the date is missing
    from the roll-ups, never shown with the results of scans it no longer has."""
    scans = f"{LANDING}/{project}/scans/"
    now = {f: h for f, h in sources.items() if f.startswith(scans)}
    for asset in DATE_ASSETS:
        provenance = lake.asset_provenance(lake.asset_rel(project, asset, date))
        if provenance is None:
            continue
        before = {f: h for f, h in provenance.get("sources", {}).items() if f.startswith(scans)}
        if before != now:
            lake.retire(project, date, f"scans changed: {', '.join(sorted(Path(f).name for f in now))}", DATE_ASSETS)
        return


def project_assets(project: str, owners: tuple[str, ...] = DEFAULT_OWNERS) -> ProjectAssets:
    """The asset definitions of one landing project (``project`` is its landing folder name)."""
    prefix = dagster_name(project)
    parts = scan_dates(project)

    def key(name: str) -> dg.AssetKey:
        return dg.AssetKey([prefix, name])

    def spec(name: str, description: str, **extra) -> dict:
        return dict(
            key=key(name),
            description=description,
            group_name=prefix,
            code_version=code_version(CODE_OF[name]),
            kinds=set(KINDS[name]),
            owners=list(owners or DEFAULT_OWNERS),
            metadata={PROJECT_KEY: project, **_column_schema(name)},
            **extra,
        )

    def ins(*names: str, all_dates: bool = False) -> dict:
        mapping = dg.AllPartitionMapping() if all_dates else None
        return {n: dg.AssetIn(key=key(n), partition_mapping=mapping) for n in names}

    # ------------------------------------------------------------------ project inputs (one validated read)

    @dg.multi_asset(
        name=f"{prefix}__project_inputs",
        outs={
            "design_elements": dg.AssetOut(
                **spec(
                    "design_elements", "Design meshes per element (metres, design frame), names, areas, file hashes."
                )
            ),
            "schedule": dg.AssetOut(**spec("schedule", "The schedule: planned (as-planned) POC per element and date.")),
            "precedence": dg.AssetOut(**spec("precedence", "Predecessor -> successor pairs, validated acyclic.")),
            "registration_settings": dg.AssetOut(
                **spec(
                    "registration_settings",
                    "The configuration in force (method, thresholds), frame origins, the coarse transform (step 2) "
                    "with its control-point residuals or automatic-search figures.",
                )
            ),
        },
        can_subset=False,
    )
    def project_inputs(context: dg.AssetExecutionContext, lake: LakeResource, pipeline_settings: PipelineSettings):
        lk = lake.lake
        with one_line_failures():
            landing = lk.fetch_landing(project)  # on disk (from S3: the cache); scans only if registration reads them
            proj = load_project(
                landing,
                coarse=pipeline_settings.coarse or None,
                scans=lambda fetch: lk.landing_scans(project, fetch=fetch),
            )
            if proj.config.name != project:
                raise PipelineError(
                    proj.files["project.toml"], f"name '{proj.config.name}' differs from its landing folder '{project}'"
                )
            config = pipeline_settings.apply(proj.config)
            virtual = stages.virtual_cloud(proj.elements, config) if config.registration.coarse == "auto" else None
            coarse = stages.coarse_registration(
                config,
                proj.control_points,
                proj.epochs,
                proj.scan_origin,
                virtual,
                landing / "scans",
                proj.crs_transform,
            )
        sources = _sources(lake.lake, proj.files.values())
        by_file = {path: lake.lake.hash_source(path) for path in {e.source for e in proj.elements}}  # one IFC: once
        design = codec.DesignElements(
            proj.elements,
            proj.design_origin,
            tuple(by_file[e.source] for e in proj.elements),
            sources,
            design_source=proj.design_source.describe() if proj.design_source.kind == "ifc" else "",
            warnings=proj.warnings,
        )
        names = pd.DataFrame(
            {
                "element": design.names,
                "global_id": [e.global_id or "" for e in design.elements],
                "file": [f for f, _ in design.files],
            }
        )
        for warning in design.warnings:
            context.log.warning(warning)
        extra = {"design_source": design.design_source} if design.design_source else {}
        if design.warnings:
            extra["input_warnings"] = dg.MetadataValue.md("\n".join(f"- {w}" for w in design.warnings))
        yield dg.Output(
            design,
            "design_elements",
            metadata={"elements": table_metadata(names), "element_count": len(names), **extra},
        )
        sched = proj.schedule.assign(date=proj.schedule["date"].astype(str))
        yield dg.Output(
            codec.Schedule(proj.schedule, sources), "schedule", metadata={"schedule": table_metadata(sched)}
        )
        prec = pd.DataFrame(proj.precedence, columns=["predecessor", "successor"])
        yield dg.Output(
            codec.Precedence(proj.precedence, sources),
            "precedence",
            metadata={"edges": len(prec), "acyclic": True, "precedence": table_metadata(prec)},
        )
        key = design_key(config, coarse, proj.design_origin, proj.scan_origin, design.files)
        settings = codec.Settings(
            config, coarse, proj.design_origin, proj.scan_origin, proj.control_points, sources, design_key=key
        )
        meta = {
            "method": config.method,
            "design_key": key,
            "coarse": config.registration.coarse,
            "parameters": dg.MetadataValue.json(config.to_dict()),
            "coarse_transform": _matrix_md(coarse.transform),
        }
        meta.update({f"auto_{k}": float(v) for k, v in coarse.figures.items()})  # coarse = auto: how far to trust it
        if len(coarse.residuals):
            meta["control_rmse_m"] = float(coarse.rmse)
        yield dg.Output(settings, "registration_settings", metadata=meta)

    # --------------------------------------------------------------------------------- step 1: virtual cloud

    @dg.asset(
        **spec("virtual_cloud", "The labelled virtual point cloud: design surfaces sampled at the configured spacing."),
        ins=ins("design_elements", "registration_settings"),
    )
    def virtual_cloud(design_elements: codec.DesignElements, registration_settings: codec.Settings):
        cloud = stages.virtual_cloud(design_elements.elements, registration_settings.config)
        stored = codec.StoredVirtualCloud(cloud, stages.scan_box(cloud, registration_settings.coarse))
        counts = pd.DataFrame(
            {"element": list(cloud.names), "points": np.bincount(cloud.labels, minlength=len(cloud.names))}
        )
        return dg.Output(
            stored,
            metadata={
                "points": dg.MetadataValue.int(len(cloud.points)),
                "spacing_m": registration_settings.config.sampling.spacing,
                "points_per_element": table_metadata(counts),
            },
        )

    # ------------------------------------------------------------------------------------------ per date

    dated = dict(partitions_def=parts, pool=DATE_POOL)  # a date run holds one slot of the dates' pool

    @dg.asset(
        **spec(
            "as_built_cloud", "The date's scan: passes merged, metres relative to the scan origin, cropped.", **dated
        ),
        ins=ins("registration_settings", "virtual_cloud"),
    )
    def as_built_cloud(
        context: dg.AssetExecutionContext,
        lake: LakeResource,
        registration_settings: codec.Settings,
        virtual_cloud: codec.StoredVirtualCloud,
    ):
        date = context.partition_key
        scans = lake.lake.scans_dir(project)
        with one_line_failures():
            check_partition(date)
            listing = lake.lake.scan_listing(project)
            for problem in listing.problems_of(date):
                raise problem
            for warning in listing.warnings():
                context.log.warning(warning)
            lake.lake.record_unread(project)  # files that are no scans: their bytes in the lineage (verify checks them)
            epochs = [e for e in listing.epochs if e.key == date]
            for path in epochs[0].files if epochs else ():  # this date's files on disk (from S3: the cache)
                lake.lake.storage.fetch(lake.lake.relpath(path))
            if not epochs:
                raise PipelineError(scans, f"no scan file for {date} (YYYY-MM-DD[_anything].las|.laz|.txt|.xyz|.csv)")
        sources = _sources(lake.lake, epochs[0].files)
        retire_if_scans_changed(lake.lake, project, date, sources)
        with one_line_failures():
            settings = registration_settings
            scan = stages.ingest(epochs[0], settings.config, settings.scan_origin, virtual_cloud.scan_box)
        files = pd.DataFrame(
            [(Path(rel).name, rel, sha) for rel, sha in sources.items()], columns=["file", "lake_path", "sha256"]
        )
        for note in scan.units.get("notes", ()):
            context.log.warning(note)
        crs = {k: v for k, v in stages.crs_columns(scan.units).items() if v != "" and not pd.isna(v)}
        return dg.Output(
            dataclasses.replace(scan, sources=sources),
            metadata={
                "points_read": dg.MetadataValue.int(scan.points_read),
                "points_kept": dg.MetadataValue.int(len(scan.points)),
                "passes": len(files),
                "scan_files": table_metadata(files),
                **crs,
            },
        )

    @dg.asset(
        **spec(
            "registration",
            "Fine registration of the date: composite transform, RMSE, match counts (Table 5.3).",
            **dated,
        ),
        ins=ins("registration_settings", "virtual_cloud", "as_built_cloud"),
        check_specs=[checks.registration_check_spec(key("registration"), parts)],
    )
    def registration(registration_settings: codec.Settings, virtual_cloud: codec.StoredVirtualCloud, as_built_cloud):
        settings = registration_settings
        limits = (settings.config.thresholds.min_matches, settings.config.thresholds.max_rmse)
        check = dict(asset_key=key("registration"), check_name=checks.REGISTRATION_QUALITY)
        try:
            reg = stages.register(build_method(settings.config), virtual_cloud.cloud, as_built_cloud, settings.coarse)
        except PipelineError as err:  # refused: the check says so on the date's partition, then the step fails
            refused = quality.registration_quality(None, *limits, refusal=str(err), figures=getattr(err, "figures", {}))
            yield checks.check_result(refused, dg.AssetCheckSeverity.ERROR, **check)
            with one_line_failures():
                raise
        row = stages.registration_row(as_built_cloud, reg, settings.coarse)
        yield dg.Output(
            codec.DateRegistration(reg, row), metadata={**registration_metadata(row), "method": settings.config.method}
        )
        yield checks.check_result(quality.registration_quality(row, *limits), dg.AssetCheckSeverity.ERROR, **check)

    @dg.asset(
        **spec(
            "registered_cloud",
            "The virtual cloud in the scan frame: the virtual cloud and the date's transform.",
            **dated,
        ),
        ins=ins("registration"),
    )
    def registered_cloud(registration: codec.DateRegistration):
        return codec.RegisteredCloud(registration.registration.transform)

    @dg.asset(
        **spec("segments", "Per-element fragments of the date (scan frame), labelled.", **dated),
        ins=ins("registration_settings", "virtual_cloud", "registration", "as_built_cloud"),
    )
    def segments(registration_settings: codec.Settings, virtual_cloud, registration, as_built_cloud):
        method = build_method(registration_settings.config)
        cloud = virtual_cloud.cloud
        seg = stages.segment(method, cloud, registration.registration, as_built_cloud)
        seg = dataclasses.replace(seg, names=cloud.names)
        counts = pd.DataFrame(
            {"element": list(cloud.names), "points": np.bincount(seg.labels, minlength=len(cloud.names))}
        )
        return dg.Output(
            seg,
            metadata={"points": dg.MetadataValue.int(len(seg.points)), "points_per_element": table_metadata(counts)},
        )

    @dg.asset(
        **spec("raw_poc", "The day's own POC per element (before the rules across dates).", **dated),
        ins=ins(
            "registration_settings", "virtual_cloud", "registration", "segments", "as_built_cloud", "design_elements"
        ),
    )
    def raw_poc(
        registration_settings: codec.Settings, virtual_cloud, registration, segments, as_built_cloud, design_elements
    ):
        method = build_method(registration_settings.config)
        raw = stages.measure(
            method, virtual_cloud.cloud, registration.registration, segments, as_built_cloud, design_elements.elements
        )
        shown = [c for c in ("element", "poc_raw", "detected", "status", "confidence") if c in raw.columns]
        return dg.Output(
            raw,
            metadata={
                "detected": int(raw["detected"].sum()),
                "elements": len(raw),
                "raw_poc": table_metadata(raw, shown),
            },
        )

    @dg.asset(
        **spec(
            "labelled_cloud",
            "The date's as-built cloud labelled by element with its distance to the design (LAZ for CloudCompare "
            "and Potree) and its plan and oblique pictures, in the lake's report folder.",
            **dated,
        ),
        ins=ins("registration_settings", "virtual_cloud", "registration", "as_built_cloud"),
    )
    def labelled_cloud(
        context: AssetExecutionContext,
        lake: LakeResource,
        registration_settings,
        virtual_cloud,
        registration,
        as_built_cloud,
    ):
        from ..report import REPORT_DIR, write_date_clouds

        settings = registration_settings
        with lake.lake.report_folder(project, pull=False) as folder:  # only this date's files are written
            clouds = write_date_clouds(
                folder / REPORT_DIR, context.partition_key, as_built_cloud.points, virtual_cloud.cloud,
                registration.registration.transform, settings.config.thresholds.match, settings.scan_origin,
                settings.config.unit_scale,
            )  # fmt: skip
        return dg.Output(clouds, metadata={"files": len(clouds.files), "cloud": clouds.files["cloud"]})

    # ------------------------------------------------------------------------------------------ roll-ups

    @dg.asset(
        **spec(
            "poc_table",
            "POC per element and scan date after the rules (never decreasing, precedence, not detected keeps its "
            "value), with planned POC and the difference (report Tables 5.5, 5.6). Covers every date whose raw "
            "POC is in the lake.",
        ),
        ins={
            **ins("raw_poc", all_dates=True),
            **ins("design_elements", "schedule", "precedence", "registration_settings"),
        },
    )
    def poc_table(lake: LakeResource, raw_poc: Dated, design_elements, schedule, precedence, registration_settings):
        dates, stale = current_dates(raw_poc, registration_settings)
        if dates:
            raw = pd.concat([raw_poc[d] for d in dates], ignore_index=True)
            poc = stages.roll_up(
                raw,
                design_elements.names,
                precedence.pairs,
                schedule.table,
                registration_settings.config,
                design_elements.elements,
            )
        else:
            poc = pd.DataFrame({c: pd.Series([], dtype=object) for c in POC_COLUMNS})
        versions = {d: raw_poc.versions[d] for d in dates}
        return dg.Output(
            codec.DatedTable(poc, tuple(dates), tuple(raw_poc.missing), dates_stale=tuple(stale), versions=versions),
            metadata={
                **_pictures(
                    poc, design_elements, schedule.table, lake.lake, project, os.environ.get(REPORT_URL_ENV, "")
                ),
                "dates": len(dates),
                "dates_included": ", ".join(dates) or "none",
                "dates_missing": ", ".join(raw_poc.missing) or "none",
                "dates_stale": ", ".join(stale) or "none",
                "date_versions": _versions_md(versions),
                "table_5_5_as_built": _text_md(poc, "poc", "As-built POC (%)  [report Table 5.5]"),
                "table_5_6_difference": _text_md(
                    poc, "difference", "As-built - as-planned (%)  [Table 5.6]", signed=True
                ),
                "poc_table": table_metadata(poc, POC_COLUMNS),
            },
        )

    @dg.asset(
        **spec(
            "registration_table",
            "Registration per scan date: points in, matched, RMSE, ICP iterations, transform (report Table 5.3).",
        ),
        ins={**ins("registration", all_dates=True), **ins("registration_settings")},
    )
    def registration_table(registration: Dated, registration_settings):
        dates, stale = current_dates(registration, registration_settings)
        rows = [registration[d].row for d in dates]
        empty = {c: pd.Series([], dtype=object) for c in ("scan_date", "points_in", "points_matched", "rmse_m")}
        table = pd.DataFrame(rows) if rows else pd.DataFrame(empty)
        shown = [
            c
            for c in ("scan_date", "points_in", "points_matched", "rmse_m", "icp_iterations", "control_rmse_m")
            if c in table.columns
        ]
        versions = {d: registration.versions[d] for d in dates}
        return dg.Output(
            codec.DatedTable(
                table, tuple(dates), tuple(registration.missing), dates_stale=tuple(stale), versions=versions
            ),
            metadata={
                "dates": len(dates),
                "dates_missing": ", ".join(registration.missing) or "none",
                "dates_stale": ", ".join(stale) or "none",
                "date_versions": _versions_md(versions),
                "table_5_3": table_metadata(table, shown),
            },
        )

    @dg.asset(
        **spec(
            "progress_report",
            "What ops staff open: heat map, difference map, S-curve, schedule variance and one HTML page per scan "
            "date with an index (report/index.html under the lake's reports/ folder for this project).",
        ),
        ins={
            **ins("poc_table", "registration_table", "design_elements", "schedule", "registration_settings"),
            **ins("labelled_cloud", "registration", all_dates=True),
        },
    )
    def progress_report(
        lake: LakeResource,
        poc_table,
        registration_table,
        design_elements,
        schedule,
        registration_settings,
        labelled_cloud: Dated,
        registration: Dated,
    ):
        from ..report import REPORT_DIR, ReportProject, write_reports

        result = stages.ProjectResult(poc=poc_table.table, registration=registration_table.table)
        files = {}
        lk = lake.lake
        with lk.report_folder(project) as report_dir:  # on S3: the render cache and pictures so far, pulled
            if not result.poc.empty:  # no date left (all withdrawn): nothing drawn, what is there is kept and listed
                settings = registration_settings
                view = ReportProject(
                    settings.config,
                    design_elements.elements,
                    schedule.table,
                    settings.design_origin,
                    settings.scan_origin,
                )
                with one_line_failures():
                    transforms = {d: registration[d].registration.transform for d in registration}
                    files = write_reports(
                        result,
                        view,
                        report_dir,
                        transforms=transforms,
                        date_clouds=dict(labelled_cloud),
                        drawn=report_dir / UI_PICTURES,  # poc_table's pictures of the same table: copied
                    )
            # every file under the report folder, named ones first (verify checks each against this listing)
            named = {Path(path).resolve(): name for name, path in files.items()}
            others = sorted(p for p in report_dir.rglob("*") if p.is_file() and not is_temp(p))  # its cache too
            ordered = sorted(files.items())
            hashes = lk.sha256_files(Path(path) for _, path in ordered)  # the hash cache written once
            listing = pd.DataFrame(
                [
                    {"name": name, "file": lk.relpath(Path(path)), "sha256": sha}
                    for (name, path), sha in zip(ordered, hashes, strict=True)
                ]
                + [
                    {"name": p.relative_to(report_dir).as_posix(), "file": lk.relpath(p), "sha256": sha256_file(p)}
                    for p in others
                    if p.resolve() not in named
                ],
                columns=["name", "file", "sha256"],
            )
        index = files.get("index", report_dir / "index.html")
        served = os.environ.get(REPORT_URL_ENV, "")
        link = (
            {"report": dg.MetadataValue.url(f"{served.rstrip('/')}/{project}/{REPORT_DIR}/index.html")}
            if served
            else {}
        )
        return dg.Output(
            listing,
            metadata={
                **link,
                "open_the_report": dg.MetadataValue.md(
                    f"`progress-pipeline report {project} --lake {lk.location}` opens it in the browser; "
                    "`progress-pipeline ui` serves it, linked here as `report`."
                ),
                "index": dg.MetadataValue.path(lk.uri(lk.relpath(Path(index)))),
                "files": len(files),
                "dates": int(result.poc["scan_date"].nunique()) if len(result.poc) else 0,
            },
        )

    @dg.asset(
        **spec(
            "owner_exports",
            "What owners' tools read back: progress.ifc (the model with each element's measured progress and "
            "each task's actual times) and issues.bcf (one topic per element off plan by more than 10 points) for "
            "an IFC design; schedule_update.csv (actual start, finish, percent complete per task) for a task "
            "schedule. None for a mesh design with a schedule.csv.",
        ),
        ins=ins("poc_table", "design_elements"),
    )
    def owner_exports(lake: LakeResource, poc_table, design_elements):
        from ..report.owners import write_owner_exports

        lk = lake.lake
        files, sources = {}, {}
        with lk.report_folder(project, pull=False) as reports:
            if len(poc_table.table):  # no date left (all withdrawn): landing may hold no scan, nothing to export
                with one_line_failures():
                    landing = lk.fetch_landing(project)  # the IFC model and the task schedule, as delivered
                    proj = load_project(landing, scans=lambda fetch: lk.landing_scans(project, fetch=fetch))
                    files = write_owner_exports(poc_table.table, proj, reports / OWNER_EXPORTS_DIR)
                sources = _sources(lk, proj.files.values())
            listing = pd.DataFrame(
                [{"name": n, "file": lk.relpath(p), "sha256": lk.hash_source(p)[1]} for n, p in files.items()],
                columns=["name", "file", "sha256"],
            )
        return dg.Output(
            dataclasses.replace(codec.Listing(listing), sources=sources),
            metadata={"files": ", ".join(files) or "none (a mesh design with a schedule.csv)"},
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
            labelled_cloud,
            poc_table,
            registration_table,
            progress_report,
            owner_exports,
        ),
    )
