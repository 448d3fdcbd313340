"""Step 7: the rules across scan dates (report 4.1.2.3).

(a) POC never decreases: an element once seen complete may be occluded later.
(b) Precedence: when an element's POC exceeds the threshold (80 %), its predecessors are set to 100 %
    (applied transitively: a predecessor set to 100 % completes its own predecessors too).
(c) An element not detected keeps max(0, its existing POC).
"""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd


def apply_rules(
    raw: pd.DataFrame, elements: Sequence[str], precedence: Sequence[tuple[str, str]], successor_complete: float = 80.0
) -> pd.DataFrame:
    """``raw``: element, scan_date, poc_raw (NaN when not detected), detected. Returns it with a ``poc`` column,
    ordered by date then element order."""
    dates = sorted(raw["scan_date"].unique())
    # (date, element) -> (detected, poc_raw), looked up once per cell (a dict, not a pandas .loc per cell)
    measured_of = {
        key: (bool(detected), poc_raw)
        for key, detected, poc_raw in zip(zip(raw["scan_date"], raw["element"]), raw["detected"], raw["poc_raw"])
    }
    if len(measured_of) != len(raw):
        raise ValueError("raw POC holds more than one row for an element and scan date")
    current = {e: 0.0 for e in elements}
    rows = []
    for date in dates:
        for element in elements:
            detected, poc_raw = measured_of.get((date, element), (False, None))
            measured = float(poc_raw) if detected else 0.0
            current[element] = max(current[element], measured)  # rules (a) and (c)
        changed = True
        while changed:  # rule (b), to a fixed point
            changed = False
            for predecessor, successor in precedence:
                if current[successor] > successor_complete and current[predecessor] < 100.0:
                    current[predecessor] = 100.0
                    changed = True
        rows.extend({"scan_date": date, "element": e, "poc": current[e]} for e in elements)
    final = pd.DataFrame(rows)
    merged = final.merge(raw, on=["scan_date", "element"], how="left")
    merged["detected"] = merged["detected"].fillna(False).astype(bool)
    return merged[["element", "scan_date", "poc", "poc_raw", "detected"] + [c for c in raw.columns if c not in ("element", "scan_date", "poc_raw", "detected")]]
