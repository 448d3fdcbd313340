"""Asset checks: each asset's lake files re-hashed against their lineage (the same check as ``progress-pipeline
verify``, ``io/verify.py``), so a tampered or corrupted file shows red on its asset in the UI.

One check, ``matches_lineage``, per asset: on the dated assets a partitioned check (the date's file and its
kept versions), on the others the asset's file and its versions; ``poc_table``'s also walks the project's
lineage chain, ``progress_report``'s the report files it lists. They run with every materialization in a
Dagster run (a run's checks follow its assets) and on demand (the asset's Checks tab: Execute). The command
line runs leave them out (they hash what they just wrote); ``verify`` checks the whole lake.
"""

from __future__ import annotations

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
    """The project's ``matches_lineage`` checks: one multi-check for the unpartitioned assets, one
    partitioned by scan date for the dated ones."""

    def specs(names, **extra):
        return [dg.AssetCheckSpec(CHECK, asset=pa.key(n), description=DESCRIPTION, **extra) for n in names]

    @dg.multi_asset_check(
        name=f"{pa.prefix}__files_match_lineage", specs=specs(DESIGN_ASSETS + ROLLUP_ASSETS), can_subset=True
    )
    def project_files(context: dg.AssetCheckExecutionContext, lake: LakeResource):
        for key in sorted(context.selected_asset_check_keys, key=str):
            asset = key.asset_key.path[-1]
            yield _result(
                key, verify_project(lake.lake, pa.project, [asset], [None], chain=asset == "poc_table", landing=False)
            )

    @dg.multi_asset_check(
        name=f"{pa.prefix}__date_files_match_lineage",
        specs=specs(DATE_ASSETS, partitions_def=pa.partitions_def),
        can_subset=True,
    )
    def date_files(context: dg.AssetCheckExecutionContext, lake: LakeResource):
        date = context.partition_key
        for key in sorted(context.selected_asset_check_keys, key=str):
            yield _result(
                key,
                verify_project(lake.lake, pa.project, [key.asset_key.path[-1]], [date], chain=False, landing=False),
            )

    return [project_files, date_files]
