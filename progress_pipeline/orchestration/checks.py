"""Asset checks (each asset's Checks tab) on what ops staff need before trusting a number. What each judges is
in ``quality.py``; a failed check of ERROR severity, and a failed run, sends an alert (``alerts.py``).

=====================  =======================  ========  ===========================================================
check                  on                       severity  fails when
=====================  =======================  ========  ===========================================================
registration_quality   registration (per date)  ERROR     the date's registration was refused (too few matched pairs,
                                                          RMSE above the limit, the pose-quality gate); emitted by the
                                                          registration step itself, so a refused date shows it too
coverage_confidence    raw_poc (per date)       WARN      an element was seen on less than ``[monitoring]
                                                          min_confidence`` of its faces (occluded ones included)
rules_consistency      poc_table                ERROR     the stored table breaks a rule across dates (a known POC
                                                          decreasing, precedence, range) or its plan arithmetic
scan_cadence           poc_table                WARN      the newest scan in landing is older than ``[monitoring]
                                                          scan_every_days`` (overdue); also run daily by a schedule
=====================  =======================  ========  ===========================================================

They run with the assets they check (in the same run); Execute on the Checks tab runs one again.
"""

from __future__ import annotations

import datetime as dt
import warnings
from typing import TYPE_CHECKING

import dagster as dg

from . import quality
from .resources import LakeResource

if TYPE_CHECKING:
    from .assets import ProjectAssets

# Per-date checks need partitioned check specs, a Dagster preview feature; said once here, not on every load.
warnings.filterwarnings(
    "ignore", message="Specifying a partitions_def on an AssetCheckSpec", category=dg.PreviewWarning
)

REGISTRATION_QUALITY = "registration_quality"
COVERAGE_CONFIDENCE = "coverage_confidence"
RULES_CONSISTENCY = "rules_consistency"
SCAN_CADENCE = "scan_cadence"
DESCRIPTIONS = {
    REGISTRATION_QUALITY: "The date's fine registration: RMSE and matched pairs against the limits that refuse a "
    "date, and the pose-quality figures of the registration step. Fails (ERROR) when the date was refused.",
    COVERAGE_CONFIDENCE: "Elements seen on less than [monitoring] min_confidence of their faces on this date "
    "(their POC is carried or uncertain). Warns.",
    RULES_CONSISTENCY: "The POC table obeys the rules across dates (a known POC never decreases, precedence, "
    "0-100) and difference = POC - planned, planned = the schedule's. Fails (ERROR) on any breach.",
    SCAN_CADENCE: "Overdue when the newest scan in landing is older than [monitoring] scan_every_days (0: no "
    "expectation). Warns; checked with every roll-up and daily.",
}


def check_result(
    outcome: quality.Outcome, severity: dg.AssetCheckSeverity, asset_key=None, check_name=None
) -> dg.AssetCheckResult:
    """An ``Outcome`` as Dagster shows it: the summary first, then the problems, then the figures."""
    meta = {"summary": dg.MetadataValue.text(outcome.summary)}
    if outcome.problems:
        shown = "\n".join(f"- {p}" for p in outcome.problems[: quality.SHOWN])
        more = len(outcome.problems) - quality.SHOWN
        meta["problems"] = dg.MetadataValue.md(shown + (f"\n- ... and {more} more" if more > 0 else ""))
    meta.update({k: v for k, v in outcome.metadata.items() if v is not None})
    return dg.AssetCheckResult(
        passed=outcome.passed,
        asset_key=asset_key,
        check_name=check_name,
        severity=severity,
        metadata=meta,
        description=outcome.summary,
    )


def registration_check_spec(key: dg.AssetKey, partitions_def) -> dg.AssetCheckSpec:
    return dg.AssetCheckSpec(
        REGISTRATION_QUALITY, asset=key, description=DESCRIPTIONS[REGISTRATION_QUALITY], partitions_def=partitions_def
    )


def monitoring_of(lake, project: str):
    """The project's ``[monitoring]`` section as landing's project.toml has it now (defaults if unreadable: a
    broken project.toml is the project inputs' failure to report, not the checks')."""
    from ..config import MonitoringConfig
    from ..errors import PipelineError
    from ..io.tables import read_project_toml

    try:
        return read_project_toml(lake.landing_dir(project) / "project.toml").monitoring
    except (PipelineError, OSError):
        return MonitoringConfig()


def quality_checks(pa: ProjectAssets) -> list[dg.AssetChecksDefinition]:
    """The project's coverage_confidence, rules_consistency and scan_cadence checks (registration_quality is
    declared on the registration asset, which emits it)."""

    @dg.asset_check(
        asset=pa.key("raw_poc"),
        name=COVERAGE_CONFIDENCE,
        description=DESCRIPTIONS[COVERAGE_CONFIDENCE],
        partitions_def=pa.partitions_def,
        additional_ins={"registration_settings": dg.AssetIn(pa.key("registration_settings"))},
    )
    def coverage_confidence(raw_poc, registration_settings) -> dg.AssetCheckResult:
        floor = registration_settings.config.monitoring.min_confidence
        return check_result(quality.coverage_confidence(raw_poc, floor), dg.AssetCheckSeverity.WARN)

    @dg.asset_check(
        asset=pa.key("poc_table"),
        name=RULES_CONSISTENCY,
        description=DESCRIPTIONS[RULES_CONSISTENCY],
        additional_ins={
            "precedence": dg.AssetIn(pa.key("precedence")),
            "schedule": dg.AssetIn(pa.key("schedule")),
            "registration_settings": dg.AssetIn(pa.key("registration_settings")),
        },
    )
    def rules_consistency(poc_table, precedence, schedule, registration_settings) -> dg.AssetCheckResult:
        threshold = registration_settings.config.thresholds.successor_complete
        outcome = quality.rules_consistency(poc_table.table, precedence.pairs, threshold, schedule.table)
        return check_result(outcome, dg.AssetCheckSeverity.ERROR)

    @dg.asset_check(asset=pa.key("poc_table"), name=SCAN_CADENCE, description=DESCRIPTIONS[SCAN_CADENCE])
    def scan_cadence(lake: LakeResource) -> dg.AssetCheckResult:
        lk = lake.lake
        dates = [e.key for e in lk.scan_listing(pa.project).epochs]  # none: overdue by the rule, not an error
        every = monitoring_of(lk, pa.project).scan_every_days
        return check_result(quality.scan_cadence(dates, dt.date.today(), every), dg.AssetCheckSeverity.WARN)

    return [coverage_confidence, rules_consistency, scan_cadence]


def cadence_checks(projects: list[ProjectAssets]) -> list[dg.AssetCheckKey]:
    return [dg.AssetCheckKey(pa.key("poc_table"), SCAN_CADENCE) for pa in projects]
