"""What the asset checks judge (orchestration/quality.py), on tables with known answers: a table the real rules
produced passes, each kind of breach is named; confidence, cadence and registration figures."""

from __future__ import annotations

import datetime as dt
import math

import pandas as pd
import pytest

from progress_pipeline.config import ProjectConfig
from progress_pipeline.orchestration import quality
from progress_pipeline.stages import roll_up

ELEMENTS = ["Abutment", "Deck", "Parapet"]
PRECEDENCE = [("Abutment", "Deck"), ("Deck", "Parapet")]
SCHEDULE = pd.DataFrame(
    {
        "element": ["Abutment", "Abutment", "Deck", "Deck", "Parapet", "Parapet"],
        "date": ["2018-07-01", "2018-07-15"] * 3,
        "planned_poc": [100.0, 100.0, 20.0, 60.0, 0.0, 10.0],
    }
)


def raw_rows() -> pd.DataFrame:
    rows = [
        # date, element, poc_raw (None: not detected), status
        ("2018-07-01", "Abutment", 70.0, "in-progress"),
        ("2018-07-01", "Deck", 30.0, "in-progress"),
        ("2018-07-01", "Parapet", None, "occluded"),
        ("2018-07-08", "Abutment", 50.0, "in-progress"),  # seen less: rule (a) keeps 70
        ("2018-07-08", "Deck", 85.0, "in-progress"),  # above 80: rule (b) completes the abutment
        ("2018-07-08", "Parapet", None, "occluded"),
        ("2018-07-15", "Abutment", 100.0, "complete"),
        ("2018-07-15", "Deck", None, "in-forms"),  # rule (e): unknown that date
        ("2018-07-15", "Parapet", 10.0, "in-progress"),
    ]
    return pd.DataFrame(
        [
            {
                "scan_date": d,
                "element": e,
                "poc_raw": math.nan if p is None else p,
                "detected": p is not None,
                "status": s,
            }
            for d, e, p, s in rows
        ]
    )


@pytest.fixture
def poc() -> pd.DataFrame:
    return roll_up(raw_rows(), ELEMENTS, PRECEDENCE, SCHEDULE, ProjectConfig(name="x"))


def test_a_table_the_rules_produced_is_consistent(poc):
    assert poc["poc"].isna().sum() == 3  # Parapet unknown twice (rule d), the deck in forms once (rule e)
    out = quality.rules_consistency(poc, PRECEDENCE, 80.0, SCHEDULE)
    assert out.passed, out.problems
    assert out.metadata["cells"] == 9 and out.metadata["unknown_cells"] == 3


def test_a_decrease_is_named_but_unknown_cells_are_not_decreases(poc):
    broken = poc.copy()
    at = (broken["element"] == "Abutment") & (broken["scan_date"] == "2018-07-15")
    broken.loc[at, ["poc", "poc_raw", "difference"]] = [90.0, 90.0, 90.0 - 100.0]
    out = quality.rules_consistency(broken, PRECEDENCE, 80.0, SCHEDULE)
    assert out.problems == ("Abutment decreases to 90 on 2018-07-15",)  # the deck's unknown 07-15 is not one
    low = poc.copy()
    at = (low["element"] == "Deck") & (low["scan_date"] == "2018-07-08")
    low.loc[at, ["poc", "difference"]] = [40.0, 40.0 - low.loc[at, "planned_poc"].iloc[0]]
    out = quality.rules_consistency(low, [], 80.0, SCHEDULE)
    assert out.problems == ("Deck on 2018-07-08: POC 40 below the day's own 85",)


def test_precedence_and_arithmetic_breaches_are_named(poc):
    broken = poc.copy()
    at = (broken["element"] == "Abutment") & (broken["scan_date"] == "2018-07-08")
    broken.loc[at, "poc"] = 70.0  # the deck is at 85: rule (b) says 100
    broken.loc[at, "difference"] = 70.0 - 100.0
    out = quality.rules_consistency(broken, PRECEDENCE, 80.0, SCHEDULE)
    assert any("Deck at 85 % on 2018-07-08 but its predecessor Abutment at 70" in p for p in out.problems)
    arithmetic = poc.copy()
    arithmetic.loc[arithmetic.index[0], "difference"] += 1.0
    out = quality.rules_consistency(arithmetic, PRECEDENCE, 80.0, SCHEDULE)
    assert [p for p in out.problems if "!= POC - planned" in p] and not out.passed
    planned = poc.copy()
    planned.loc[planned.index[1], ["planned_poc", "difference"]] = [99.0, planned["poc"].iloc[1] - 99.0]
    out = quality.rules_consistency(planned, PRECEDENCE, 80.0, SCHEDULE)
    assert any("planned 99.0 but the schedule says 20.0" in p for p in out.problems)


def test_coverage_confidence_flags_elements_seen_on_too_little_of_their_faces():
    raw = pd.DataFrame(
        {
            "element": ["A", "B", "C"],
            "confidence": [0.9, 0.3, 0.0],
            "status": ["complete", "in-progress", "occluded"],
        }
    )
    out = quality.coverage_confidence(raw, 0.5)
    assert not out.passed and out.problems == (
        "B: 0.30 of its faces seen (in-progress)",
        "C: 0.00 of its faces seen (occluded)",
    )
    assert quality.coverage_confidence(raw, 0.0).passed
    assert quality.coverage_confidence(raw.drop(columns="confidence"), 0.5).passed  # spr811 reports none


def test_scan_cadence_overdue_only_past_the_expected_interval():
    dates = ["2018-06-22", "2018-07-06"]
    assert quality.scan_cadence(dates, dt.date(2018, 7, 13), 7).passed  # 7 days: due today, not overdue
    late = quality.scan_cadence(dates, dt.date(2018, 7, 14), 7)
    assert not late.passed and "overdue: newest scan 2018-07-06, 8 days ago" in late.summary
    assert late.metadata["days_since"] == 8
    assert quality.scan_cadence(dates, dt.date(2030, 1, 1), 0).passed  # no expectation set
    assert not quality.scan_cadence([], dt.date(2018, 7, 1), 7).passed


def test_registration_quality_reads_the_row_and_the_pose_figures_when_present():
    row = {"rmse_m": 0.021, "points_matched": 25_000, "explained_share": 0.82, "gate_support": 0.7, "other": 1}
    out = quality.registration_quality(row, 500, 0.05)
    assert out.passed and out.summary == "RMSE 0.021 m, 25,000 matched pairs"
    assert out.metadata["explained_share"] == 0.82 and out.metadata["gate_support"] == 0.7
    assert "other" not in out.metadata
    bare = quality.registration_quality({"rmse_m": 0.06, "points_matched": 100}, 500, 0.05)  # no pose figures
    assert not bare.passed and bare.problems == ("100 matched pairs, fewer than 500", "RMSE 0.060 m above 0.050 m")
    refused = quality.registration_quality(None, 500, 0.05, refusal="only 28 virtual points ...", figures={})
    assert not refused.passed and refused.summary == "only 28 virtual points ..."


def test_the_monitoring_section_is_typed_with_bounds():
    from progress_pipeline.errors import ConfigError
    from progress_pipeline.io.tables import project_config_from_dict

    config = project_config_from_dict({"name": "x", "monitoring": {"scan_every_days": 7, "owners": ["team:ops"]}})
    assert config.monitoring.scan_every_days == 7 and config.monitoring.min_confidence == 0.5
    for bad, says in (
        ({"scan_every_days": -1}, "monitoring.scan_every_days must be an integer >= 0 and <= 366, got -1"),
        ({"owners": ["bob"]}, "monitoring.owners must be a list of asset owners"),  # Dagster would refuse it
        ({"alert_webhook": "ftp://x"}, "monitoring.alert_webhook"),
    ):
        with pytest.raises(ConfigError, match=says.replace(".", r"\.")):
            project_config_from_dict({"name": "x", "monitoring": bad})
