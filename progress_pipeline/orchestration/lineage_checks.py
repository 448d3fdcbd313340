"""Asset checks: each asset's lake files re-hashed against their lineage (the same check as ``progress-pipeline
verify``, ``io/verify.py``), so a tampered or corrupted file shows red on its asset in the UI.

One check, ``matches_lineage``, per asset: its file(s) and their kept versions; ``poc_table``'s also walks
the project's lineage chain, ``progress_report``'s the report files it lists. They run with every
materialization in a Dagster run (a run's checks follow its assets), hourly by a schedule (so an edit made
later turns red too) and on demand (the asset's Checks tab: Execute). The command line runs leave them out
(they hash what they just wrote); ``verify`` checks the whole lake, landing files included.
"""

import dagster as dg

from ..io.verify import verify_project
from .assets import DATE_ASSETS, DESIGN_ASSETS, ROLLUP_ASSETS, ProjectAssets
from .resources import LakeResource

CHECK = "matches_lineage"
DESCRIPTION = "The asset's lake file(s) have the sha256 its lineage records (run `progress-pipeline verify`)."
SHOWN = 20  # mismatches listed in a check's metadata


def _result(key: dg.AssetCheckKey, mismatches) -> dg.AssetCheckResult:
    lines = [str(m) for m in mismatches]
    return dg.AssetCheckResult(
        asset_key=key.asset_key,
        check_name=key.name,
        passed=not lines,
        severity=dg.AssetCheckSeverity.ERROR,
        metadata={
            "mismatches": dg.MetadataValue.int(len(lines)),
            "files": dg.MetadataValue.md("\n".join(f"- `{line}`" for line in lines[:SHOWN]) or "all match"),
        },
    )


def project_checks(pa: ProjectAssets) -> list[dg.AssetChecksDefinition]:
    """The project's ``matches_lineage`` checks, one multi-check over all its assets. Unpartitioned, so they
    can run on their own (``lake_checks_job``, hourly and on demand); inside a date's run they check that
    date's files only, elsewhere every date's."""

    @dg.multi_asset_check(
        name=f"{pa.prefix}__files_match_lineage",
        specs=[
            dg.AssetCheckSpec(CHECK, asset=pa.key(n), description=DESCRIPTION)
            for n in DESIGN_ASSETS + DATE_ASSETS + ROLLUP_ASSETS
        ],
        can_subset=True,
    )
    def files_match_lineage(context: dg.AssetCheckExecutionContext, lake: LakeResource):
        date = context.run.tags.get("dagster/partition")
        for key in sorted(context.selected_asset_check_keys, key=str):
            asset = key.asset_key.path[-1]
            if asset in DATE_ASSETS:
                partitions = [date] if date else None
            else:
                partitions = [None]
            found = verify_project(
                lake.lake, pa.project, [asset], partitions, chain=asset == "poc_table", landing=False
            )
            yield _result(key, found)

    return [files_match_lineage]


def lake_checks_job(pa: ProjectAssets):
    """Every ``matches_lineage`` check of the project, without materializing anything."""
    keys = [pa.key(n) for n in DESIGN_ASSETS + DATE_ASSETS + ROLLUP_ASSETS]
    return dg.define_asset_job(
        f"{pa.prefix}_lake_checks_job",
        # these checks only: registration_quality is emitted by the registration step itself (checks.py)
        selection=dg.AssetSelection.checks(*[dg.AssetCheckKey(k, CHECK) for k in keys]),
        description=f"Re-hash {pa.project}'s lake files against their lineage (the checks of every asset).",
    )


def lake_checks_schedule(pa: ProjectAssets, cron: str = "17 * * * *") -> dg.ScheduleDefinition:
    """Hourly (running by default): a file edited after it was written turns its asset's check red."""
    return dg.ScheduleDefinition(
        name=f"{pa.prefix}_lake_checks_schedule",
        job=lake_checks_job(pa),
        cron_schedule=cron,
        default_status=dg.DefaultScheduleStatus.RUNNING,
        description=f"Hourly: re-hash {pa.project}'s lake files against their lineage.",
    )
