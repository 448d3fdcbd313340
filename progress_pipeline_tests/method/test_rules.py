"""Steps 7-8: the rules across dates on hand-worked tables, and the comparison with the plan."""

import datetime as dt

import numpy as np
import pandas as pd

from progress_pipeline.method.planning import compare_with_plan, planned_poc
from progress_pipeline.method.rules import apply_rules

DATES = ["2018-06-22", "2018-07-06", "2018-07-13"]


def raw(rows):
    return pd.DataFrame(
        [
            {"element": e, "scan_date": d, "poc_raw": (np.nan if p is None else p), "detected": p is not None}
            for e, d, p in rows
        ]
    )


def table(result, element):
    return result[result.element == element].sort_values("scan_date")["poc"].tolist()


def test_occluded_element_stays_complete():
    result = apply_rules(raw([("Wall", DATES[0], 100), ("Wall", DATES[1], None), ("Wall", DATES[2], 60)]), ["Wall"], [])
    assert table(result, "Wall") == [100, 100, 100]
    assert (
        result[result.scan_date == DATES[1]].detected.item() is False
        or not result[result.scan_date == DATES[1]].detected.item()
    )


def test_poc_never_decreases_and_not_detected_is_zero_until_seen():
    result = apply_rules(raw([("Deck", DATES[0], None), ("Deck", DATES[1], 35), ("Deck", DATES[2], 31)]), ["Deck"], [])
    assert table(result, "Deck") == [0, 35, 35]


def test_occluded_before_first_seen_is_unknown_not_zero():
    rows = raw(
        [
            ("Wall", DATES[0], None),
            ("Wall", DATES[1], None),
            ("Wall", DATES[2], 100),
            ("Deck", DATES[0], None),
            ("Deck", DATES[1], None),
            ("Deck", DATES[2], 40),
        ]
    )
    rows["status"] = ["occluded", "occluded", "complete", "not-started", "occluded", "in-progress"]
    result = apply_rules(rows, ["Wall", "Deck"], [])
    wall = table(result, "Wall")
    assert np.isnan(wall[0]) and np.isnan(wall[1]) and wall[2] == 100  # nobody saw it: unknown, then seen
    assert table(result, "Deck") == [0, 0, 40]  # seen empty, then occluded: keeps its observed 0


def test_in_forms_is_unknown_that_date_and_keeps_what_was_known_for_later():
    """Seen empty, then standing in forms (a lift may be cast inside: unknown, not 0 % and not its last 0),
    then stripped and read; an element complete before stays complete in forms (a parapet re-formed)."""
    rows = raw(
        [
            ("Wall", DATES[0], None),
            ("Wall", DATES[1], None),
            ("Wall", DATES[2], 100),
            ("Slab", DATES[0], 100),
            ("Slab", DATES[1], None),
            ("Slab", DATES[2], None),
        ]
    )
    rows["status"] = ["not-started", "in-forms", "complete", "complete", "in-forms", "not-started"]
    result = apply_rules(rows, ["Wall", "Slab"], [])
    wall = table(result, "Wall")
    assert wall[0] == 0 and np.isnan(wall[1]) and wall[2] == 100
    assert table(result, "Slab") == [100, 100, 100]
    rows = raw([("Wall", DATES[0], 30), ("Wall", DATES[1], None), ("Wall", DATES[2], None)])
    rows["status"] = ["in-progress", "in-forms", "not-started"]
    assert np.isnan(table(apply_rules(rows, ["Wall"], []), "Wall")[1])
    assert table(apply_rules(rows, ["Wall"], []), "Wall")[2] == 30  # the forms stripped, not seen: keeps 30


def test_occluded_after_its_forms_is_unknown_until_seen_again():
    """Seen empty, in forms, then hidden (long-skewed's wingwalls: in forms on 07-13, behind the spoil on 07-24,
    complete): not its 0 % of before the forms, unknown; seen again, read. Complete before: stays complete."""
    dates = [*DATES, "2018-07-24"]
    rows = raw([("Wall", dates[0], None), ("Wall", dates[1], None), ("Wall", dates[2], None), ("Wall", dates[3], 100)])
    rows["status"] = ["not-started", "in-forms", "occluded", "complete"]
    wall = table(apply_rules(rows, ["Wall"], []), "Wall")
    assert wall[0] == 0 and np.isnan(wall[1]) and np.isnan(wall[2]) and wall[3] == 100
    rows = raw([("Wall", d, None) for d in dates])  # seen empty after the forms, then hidden: 0, as before them
    rows["status"] = ["not-started", "in-forms", "not-started", "occluded"]
    wall = table(apply_rules(rows, ["Wall"], []), "Wall")
    assert wall[0] == 0 and np.isnan(wall[1]) and wall[2] == 0 and wall[3] == 0
    rows = raw([("Slab", DATES[0], 100), ("Slab", DATES[1], None), ("Slab", DATES[2], None)])
    rows["status"] = ["complete", "in-forms", "occluded"]
    assert table(apply_rules(rows, ["Slab"], []), "Slab") == [100, 100, 100]


def test_precedence_completes_an_unknown_predecessor():
    rows = raw([("Wall", DATES[0], None), ("Panel", DATES[0], 90)])
    rows["status"] = ["occluded", "in-progress"]
    result = apply_rules(rows, ["Wall", "Panel"], [("Wall", "Panel")])
    assert table(result, "Wall") == [100]


def test_precedence_raises_predecessors_when_successor_exceeds_80():
    rows = [
        ("Abutment", DATES[0], 30),
        ("Deck", DATES[0], 20),
        ("Parapet", DATES[0], None),
        ("Abutment", DATES[1], None),
        ("Deck", DATES[1], 81),
        ("Parapet", DATES[1], None),
        ("Abutment", DATES[2], 40),
        ("Deck", DATES[2], 70),
        ("Parapet", DATES[2], 85),
    ]
    precedence = [("Abutment", "Deck"), ("Deck", "Parapet")]
    result = apply_rules(raw(rows), ["Abutment", "Deck", "Parapet"], precedence)
    assert table(result, "Abutment") == [30, 100, 100]  # Deck at 81 > 80 completes the abutment (occluded then)
    assert table(result, "Deck") == [20, 81, 100]  # Parapet at 85 completes the deck
    assert table(result, "Parapet") == [0, 0, 85]


def test_precedence_at_exactly_80_does_not_trigger_and_applies_transitively():
    rows = [
        ("A", DATES[0], 10),
        ("B", DATES[0], 10),
        ("C", DATES[0], 80),
        ("A", DATES[1], 10),
        ("B", DATES[1], 10),
        ("C", DATES[1], 90),
    ]
    result = apply_rules(raw(rows), ["A", "B", "C"], [("A", "B"), ("B", "C")])
    assert table(result, "B") == [10, 100]
    assert table(result, "A") == [10, 100]  # B completed by C completes A


def test_planned_poc_exact_interpolated_and_before_schedule():
    schedule = pd.DataFrame(
        {"element": ["Deck", "Deck"], "date": [dt.date(2018, 7, 1), dt.date(2018, 7, 11)], "planned_poc": [0.0, 100.0]}
    )
    assert planned_poc(schedule, "Deck", "2018-07-01") == 0
    assert planned_poc(schedule, "Deck", "2018-07-06") == 50
    assert planned_poc(schedule, "Deck", "2018-08-01") == 100
    assert planned_poc(schedule, "Deck", "2018-06-01") is None
    assert planned_poc(schedule, "Wall", "2018-07-06") is None


def test_difference_is_built_minus_planned():
    final = pd.DataFrame({"element": ["Deck"], "scan_date": ["2018-07-06"], "poc": [34.0]})
    schedule = pd.DataFrame({"element": ["Deck"], "date": [dt.date(2018, 7, 6)], "planned_poc": [30.0]})
    out = compare_with_plan(final, schedule)
    assert out.difference.item() == 4 and out.planned_poc.item() == 30


# ----------------------------------------------------------------------------------- rule (f): the load path


def _occluded_where_none(rows):
    table_ = raw(rows)
    table_["status"] = ["occluded" if p is None else ("not-started" if p == 0 else "in-progress") for _, _, p in rows]
    table_.loc[table_["poc_raw"] == 0, "detected"] = False
    return table_


def test_a_never_seen_element_resting_on_one_not_started_is_not_started_that_date_only():
    rows = [
        ("Deck", DATES[0], 0),  # seen, nothing of it built
        ("Sidewalk", DATES[0], None),  # never seen
        ("Parapet", DATES[0], None),  # rests on the sidewalk: not started by the chain
        ("Deck", DATES[1], 100),
        ("Sidewalk", DATES[1], None),  # on a finished deck, still unseen: nobody knows
        ("Parapet", DATES[1], None),
    ]
    supports = [("Deck", "Sidewalk"), ("Sidewalk", "Parapet")]
    result = apply_rules(_occluded_where_none(rows), ["Deck", "Sidewalk", "Parapet"], supports, 80.0, 10.0, supports)
    assert table(result, "Sidewalk")[0] == 0 and np.isnan(table(result, "Sidewalk")[1])
    assert table(result, "Parapet")[0] == 0 and np.isnan(table(result, "Parapet")[1])
    first = result[result.scan_date == DATES[0]].set_index("element")["status"]
    assert first["Sidewalk"] == first["Parapet"] == "not-started"


def test_rule_f_needs_the_load_path_a_predecessor_below_the_threshold_and_no_forms():
    rows = [
        ("Wingwall", DATES[0], 0),
        ("Approach", DATES[0], None),
        ("Girders", DATES[0], 12),
        ("Deck", DATES[0], None),
    ]
    elements = ["Wingwall", "Approach", "Girders", "Deck"]
    precedence = [("Wingwall", "Approach"), ("Girders", "Deck")]
    # the approach slab is beside the wingwall, not on it; girders at 12 % can carry a first deck pour
    result = apply_rules(_occluded_where_none(rows), elements, precedence, 80.0, 10.0, [("Girders", "Deck")])
    assert np.isnan(table(result, "Approach")[0]) and np.isnan(table(result, "Deck")[0])
    in_forms = _occluded_where_none([("Deck", DATES[0], 0), ("Sidewalk", DATES[0], None)])
    in_forms.loc[in_forms.element == "Sidewalk", "status"] = "in-forms"  # forms on it: something is being built
    result = apply_rules(in_forms, ["Deck", "Sidewalk"], [("Deck", "Sidewalk")], 80.0, 10.0, [("Deck", "Sidewalk")])
    assert np.isnan(table(result, "Sidewalk")[0])
    # without the threshold (spr811's tables, the report's rules) nothing is inferred
    rows = [("Deck", DATES[0], 0), ("Sidewalk", DATES[0], None)]
    assert np.isnan(
        table(apply_rules(_occluded_where_none(rows), ["Deck", "Sidewalk"], [("Deck", "Sidewalk")]), "Sidewalk")[0]
    )
