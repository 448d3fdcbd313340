"""Issue 13's failure patterns, each on a small scripted scene of the bridge family with a known true POC,
scored with the default method (``coverage``).

Three one-date scenes of a 12 m slab bridge (two spans of 11 m for the pier), 100 k points, control points:

- ``finished``: the bridge complete but for a parapet not started and an approach slab not started with
  fill placed flush with its top; wingwalls backfilled to just below their tops (seen from the deck lanes
  mostly from above), one with spoil heaped against it;
- ``early_new``: a new bridge early on, scanned from a haul road beside it: one abutment complete, the other
  60 % up in lifts with forms set for the rest, a bent 50 % up, a wingwall's first lift cast inside
  full-height forms, the superstructure not started;
- ``early_staged``: a staged bridge on its first date, scanned from the open half and a haul road: the first
  stage (half the abutments, deck and approach slabs, the right wingwalls and parapet) complete, the second
  half of one abutment in forms, the left wingwalls and parapet not started, spoil against a wingwall.

The scenes carry no precedence: the method's own reading of each element is tested, not rule (b) filling it
in from a successor. Tolerances: 10 points — the issue's acceptance counts a cell more than 10 points off as
a failure (a complete element must read >= 90, a not-started one <= 10 and not *occluded*: it is in the open,
truth's screened share < 30 %). Patterns today's method gets wrong are xfail (strict) with the value measured.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from progress_pipeline.model import OCCLUDED
from progress_pipeline.orchestration.runner import run_in_lake
from progress_pipeline.simulate.family.clutter import Spoil
from progress_pipeline.simulate.family.design import wingwall_quad
from progress_pipeline.simulate.family.params import draw_params
from progress_pipeline.simulate.family.project import write_project
from progress_pipeline.simulate.family.scripted import scripted_site
from progress_pipeline.simulate.family.sequence import PassPlan

TOLERANCE = 10.0
POINTS = 100_000
SEED = 7
BRIDGE = dict(
    spans=(12.0,),
    width=9.0,
    skew_deg=10.0,
    superstructure="slab",
    deck_thickness=0.55,
    girder_depth=0.0,
    girder_width=0.0,
    girder_count=0,
    abutment="seat",
    abutment_exposed=1.5,
    wingwalls="flared",
    wingwall_flare_deg=30.0,
    wingwall_length=4.5,
    wingwall_top_drop=0.5,
    backfill_below_wall_top=0.1,
    approach_length=5.0,
    sidewalks=(),
    parapets=("L", "R"),
    staged=False,
    side_roads=("R",),
    units="m",
    crs="local",
    coarse="control-points",
    noise=0.03,
    noisy_pass=False,
    outlier_share=0.005,
    drift_scale=1.0,
    bearing_deg=10.0,  # the start end is S
)
LANES = (PassPlan("lane", "R", False, 0.0, 1.0), PassPlan("lane", "L", True, 0.0, 1.0))
HAUL_ROAD = (PassPlan("side", "R", False, 0.0, 1.0), PassPlan("side", "R", True, 0.3, 1.0))


def _spoil_against(bridge: dict, end: str, side: str, along: float, out: float, radii, height: float) -> Spoil:
    """A pile heaped against a wingwall's outer face (standing on every date)."""
    q = wingwall_quad(draw_params(SEED, **bridge), end, side)
    axis = (q[1] - q[0]) / np.linalg.norm(q[1] - q[0])
    outward = (q[2] - q[1]) / np.linalg.norm(q[2] - q[1])
    centre = q[0] + along * (q[1] - q[0]) + out * outward
    return Spoil(tuple(float(v) for v in centre), radii, math.atan2(axis[1], axis[0]), height, -1e9, 1e9, None)


def _scored(tmp_path_factory, name: str, site) -> pd.DataFrame:
    work = tmp_path_factory.mktemp(name)
    root = write_project(work / "p", site, points_per_epoch=POINTS)
    result = run_in_lake(root, work / "lake", method="coverage", report=False)
    truth = pd.read_csv(root / "truth" / "truth.csv", dtype={"date": str}).rename(columns={"date": "scan_date"})
    return result.poc.merge(truth, on=["element", "scan_date"]).set_index("element")


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> pd.DataFrame:
    pile = _spoil_against(BRIDGE, "start", "R", 0.55, 1.4, (2.5, 1.6), 2.0)
    site = scripted_site(
        SEED,
        [10],
        built={"Parapet_L": [0.0], "ApproachSlab_N": [0.0]},
        fill={"ApproachSlab_N": [0.01]},
        spoil=(pile,),
        passes=LANES,
        **BRIDGE,
    )
    return _scored(tmp_path_factory, "finished", site)


@pytest.fixture(scope="module")
def early_new(tmp_path_factory) -> pd.DataFrame:
    bridge = dict(BRIDGE, spans=(11.0, 11.0), pier="bent", pier_columns=3)
    later = ("Girders_Span_1", "Girders_Span_2", "Deck_Span_1", "Deck_Span_2", "Parapet_L", "Parapet_R")
    later += ("ApproachSlab_S", "ApproachSlab_N", "Wingwall_NL", "Wingwall_SL")
    built = {name: [0.0] for name in later}
    built.update({"Abutment_S": [0.6], "Wingwall_SR": [0.5], "Wingwall_NR": [0.4], "Pier_1": [0.5]})
    forms = {"Abutment_S": [(0.6, 1.0)], "Wingwall_SR": [(0.5, 1.0)], "Wingwall_NR": [(0.0, 1.0)]}
    pits = {name: [True] for name in ("Abutment_S", "Wingwall_SR", "Wingwall_NR", "Pier_1")}
    site = scripted_site(SEED, [10], built=built, forms=forms, pits=pits, passes=HAUL_ROAD, **bridge)
    return _scored(tmp_path_factory, "early_new", site)


@pytest.fixture(scope="module")
def early_staged(tmp_path_factory) -> pd.DataFrame:
    bridge = dict(BRIDGE, staged=True, stage_side="R")
    pile = _spoil_against(bridge, "start", "R", 0.6, 1.2, (2.2, 1.5), 1.8)
    half = {name: [0.5] for name in ("Abutment_S", "Abutment_N", "Deck_Span_1", "ApproachSlab_S", "ApproachSlab_N")}
    built = {**half, "Wingwall_SL": [0.0], "Wingwall_NL": [0.0], "Parapet_L": [0.0]}
    site = scripted_site(
        SEED,
        [10],
        built=built,
        forms={"Abutment_S": [(0.5, 1.0)]},
        pits={"Abutment_S": [True]},
        spoil=(pile,),
        passes=(PassPlan("lane", "R", False, 0.0, 1.0), PassPlan("side", "R", True, 0.0, 1.0)),
        **bridge,
    )
    return _scored(tmp_path_factory, "early_staged", site)


def _within(cells: pd.DataFrame, name: str, tolerance: float = TOLERANCE) -> None:
    row = cells.loc[name]
    assert not math.isnan(row["poc"]), f"{name}: unknown ({row['status']}), true {row['true_poc']}"
    assert abs(row["poc"] - row["true_poc"]) <= tolerance, f"{name}: {row['poc']} against {row['true_poc']}"


def _not_started(cells: pd.DataFrame, name: str) -> None:
    row = cells.loc[name]
    assert row["true_poc"] == 0 and row["screened_share"] < 0.3  # the scene is what the test says
    assert row["status"] != OCCLUDED, f"{name}: reported occluded, in the open (screened {row['screened_share']})"
    assert row["poc"] <= TOLERANCE, f"{name}: {row['poc']}"


# ------------------------------------------------------------------------------------------ complete, screened


@pytest.mark.xfail(
    strict=True,
    reason="issue 13: wingwall complete from the first date, partly screened by terrain and neighbours "
    "(screened share 0.77) - today reads 32",
)
def test_wingwall_complete_from_the_first_date_partly_screened_reads_complete(early_staged):
    assert early_staged.loc["Wingwall_NR", "category"] == "complete-screened"
    _within(early_staged, "Wingwall_NR")


@pytest.mark.xfail(
    strict=True, reason="issue 13: wingwall complete from the first date, spoil heaped against it - today reads 48"
)
def test_wingwall_complete_from_the_first_date_under_spoil_reads_complete(early_staged):
    assert early_staged.loc["Wingwall_SR", "category"] == "complete-screened"
    _within(early_staged, "Wingwall_SR")


def test_complete_wingwalls_seen_mostly_from_above_read_complete(finished):
    for name in ("Wingwall_SL", "Wingwall_SR", "Wingwall_NL", "Wingwall_NR"):
        assert finished.loc[name, "category"] == "complete-screened"
        _within(finished, name)


# ------------------------------------------------------------------------------------------ not started


def test_not_started_parapet_on_a_finished_deck_reads_not_started(finished):
    _not_started(finished, "Parapet_L")


def test_not_started_parapet_on_an_early_date_reads_not_started(early_staged):
    _not_started(early_staged, "Parapet_L")


@pytest.mark.xfail(
    strict=True,
    reason="issue 13: elements not yet started on an early date (decks, a parapet) - today read occluded (unknown)",
)
def test_elements_not_started_on_an_early_date_read_not_started(early_new):
    in_open = early_new[(early_new["category"] == "not-started") & (early_new["screened_share"] < 0.3)]
    assert set(in_open.index) >= {"Deck_Span_1", "Deck_Span_2", "Parapet_R"}
    for name in in_open.index:
        _not_started(early_new, name)


@pytest.mark.xfail(strict=True, reason="issue 13: approach slab not started, fill flush with its top - today reads 100")
def test_approach_slab_not_started_with_fill_flush_reads_not_started(finished):
    assert finished.loc["ApproachSlab_N", "category"] == "fill-flush"
    _within(finished, "ApproachSlab_N")


# ------------------------------------------------------------------------------------------ partly built


def test_half_built_abutment_in_forms_on_an_early_date_reads_its_share(early_staged):
    assert early_staged.loc["Abutment_S", "category"] == "forms"  # the first stage's half, forms on the rest
    _within(early_staged, "Abutment_S")


@pytest.mark.xfail(
    strict=True,
    reason="issue 13: half-built abutment (a staged half, no forms), early date - today reads 80 against 50",
)
def test_half_built_abutment_on_an_early_date_reads_its_share(early_staged):
    assert early_staged.loc["Abutment_N", "category"] == "partial-slab"
    _within(early_staged, "Abutment_N")


def test_abutment_part_way_up_in_lifts_with_forms_reads_its_share(early_new):
    """Read 41 (truth 60) until the scan's registration thinning was anchored in the frame (issue 19)."""
    assert early_new.loc["Abutment_S", "category"] == "forms"
    _within(early_new, "Abutment_S")


def test_wall_cast_inside_full_height_forms_is_unknown_or_its_share(early_new):
    """Forms standing full height hide whether the lift inside is cast: unknown is an honest answer, a
    confident wrong number is not."""
    row = early_new.loc["Wingwall_NR"]
    assert row["category"] == "forms" and row["true_poc"] == 40
    assert math.isnan(row["poc"]) or abs(row["poc"] - row["true_poc"]) <= TOLERANCE


@pytest.mark.xfail(strict=True, reason="issue 13: pier (bent) built in lifts, half up - today reads 17 against 50")
def test_pier_built_in_lifts_reads_its_share(early_new):
    assert early_new.loc["Pier_1", "category"] == "partial-lifts"
    _within(early_new, "Pier_1")
