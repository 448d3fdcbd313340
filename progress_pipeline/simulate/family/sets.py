"""The fixed seed sets of the bridge family: one to tune the method on, one that is only ever scored.

Both are drawn from the same distribution (params.py); the held-out seeds are simply other seeds. Every
pattern issue 13 lists occurs in both (truth.PATTERNS; checked by the tests). Never tune against HELDOUT.
"""

from __future__ import annotations

DEV_SEEDS: tuple[int, ...] = tuple(range(101, 113))
HELDOUT_SEEDS: tuple[int, ...] = tuple(range(201, 213))
SETS: dict[str, tuple[int, ...]] = {"dev": DEV_SEEDS, "heldout": HELDOUT_SEEDS}
