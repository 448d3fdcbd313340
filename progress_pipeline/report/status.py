"""Element status for the pictures (not started / in progress / complete / occluded / in forms), and its colours.

A method that can tell the status itself fills ``ElementResult.status`` (the ``status`` column of the POC
table); that value wins. Otherwise it is derived from the final POC (after the rules) and the day's
detection, in this order:

    not detected and POC 0        -> not-started
    POC >= 95                     -> complete     (also when hidden today: it was seen, or inferred, complete)
    not detected (and 0 < POC < 95) -> occluded   (built before, not seen on this date)
    otherwise                     -> in-progress

95 % is "complete" because the report reads 96-99 % on a finished slab as complete (section 5.2: the
convex hull misses a few boundary points).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..model import COMPLETE, COMPLETE_AT, IN_FORMS, IN_PROGRESS, NOT_STARTED, OCCLUDED

STATUS_LABELS = {
    NOT_STARTED: "not started",
    IN_PROGRESS: "in progress",
    COMPLETE: "complete",
    OCCLUDED: "occluded",
    IN_FORMS: "in forms",
}
# grey, amber, green, blue, purple (colour-blind safe enough with the labels next to them)
STATUS_COLOURS = {
    NOT_STARTED: "#9e9e9e",
    IN_PROGRESS: "#ffb300",
    COMPLETE: "#43a047",
    OCCLUDED: "#1e88e5",
    IN_FORMS: "#8e24aa",
}


def derive_status(poc: float, detected: bool) -> str:
    if poc is None or (isinstance(poc, float) and np.isnan(poc)):
        poc = 0.0
    if not detected and poc <= 0:
        return NOT_STARTED
    if poc >= COMPLETE_AT:
        return COMPLETE
    if not detected:
        return OCCLUDED
    return IN_PROGRESS


def element_status(poc_df: pd.DataFrame) -> pd.Series:
    """Status per row of the POC table (index aligned): the method's ``status`` if non-empty, else derived."""
    given = poc_df["status"] if "status" in poc_df.columns else pd.Series("", index=poc_df.index)
    derived = [
        derive_status(float(p) if pd.notna(p) else 0.0, bool(d)) for p, d in zip(poc_df["poc"], poc_df["detected"])
    ]
    out = [g if isinstance(g, str) and g.strip() else d for g, d in zip(given, derived)]
    return pd.Series(out, index=poc_df.index, name="status")


def status_rgba(status: str) -> tuple[int, int, int, int]:
    """8-bit RGBA of a status colour (unknown statuses are dark grey)."""
    colour = STATUS_COLOURS.get(status, "#424242").lstrip("#")
    return (int(colour[0:2], 16), int(colour[2:4], 16), int(colour[4:6], 16), 255)
