"""A family bridge with a hand-written site instead of a drawn construction: the built fraction of every
element on each date, the forms, pits, approach fill and spoil, the drives. For small scenes that
reproduce one situation exactly (progress_pipeline_tests/method/test_patterns.py).
"""

from __future__ import annotations

import datetime as dt
from dataclasses import replace

from .clutter import Spoil
from .design import design_bridge
from .params import draw_params
from .project import FamilySite
from .sequence import STAGE_ONE, ElementPlan, FormWindow, PassPlan, Pour, build_sequence
from .site import SiteDate


def scripted_site(
    seed: int,
    days: list[int],
    built: dict[str, list[float]],
    rest: float = 1.0,
    forms: dict[str, list[tuple[float, float] | None]] | None = None,
    pits: dict[str, list[bool]] | None = None,
    fill: dict[str, list[float | None]] | None = None,
    spoil: tuple[Spoil, ...] = (),
    passes: tuple[PassPlan, ...] = (PassPlan("lane", "R", False, 0.0, 1.0),),
    precedence: bool = False,
    **overrides,
) -> FamilySite:
    """The bridge of ``seed`` (``overrides`` pin its knobs) on scan days ``days``:

    built   element -> built fraction on each date (other elements: ``rest`` on every date); the build
            direction of each element is the one its drawn sequence gives
    forms   element -> (lo, hi) fractions with forms standing, or None, per date
    pits    element -> a pit open around its unbuilt part, per date
    fill    approach slab -> fill top below its design top (m) on its unbuilt part, or None, per date
    spoil   piles standing on every date; ``passes`` the drives of every date
    precedence  write the structural precedence (default not: a small scene tests the method's own reading
            of an element, not rule (b) filling it in from a successor)
    """
    params = draw_params(seed, **overrides)
    design = design_bridge(params)
    drawn = build_sequence(design)
    forms, pits, fill = forms or {}, pits or {}, fill or {}
    n = len(days)
    plans = {}
    for name, plan in drawn.plans.items():
        fractions = built.get(name, [rest] * n)
        pours = [Pour(STAGE_ONE, STAGE_ONE, fractions[0])] if fractions[0] > 0 else []
        pours += [Pour(d - 0.5, d - 0.5, f) for d, f, prev in zip(days[1:], fractions[1:], fractions) if f > prev]
        windows = [FormWindow(d - 0.4, d + 0.4, *w) for d, w in zip(days, forms.get(name, [None] * n)) if w]
        plans[name] = ElementPlan(name, plan.direction, plan.vector, tuple(pours), tuple(windows))
    pit_windows = {}
    for name, flags in pits.items():
        open_days = [d for d, open_ in zip(days, flags) if open_]
        if open_days:  # one excavation, from its first date to its last, around what was still to build
            lo = plans[name].built(min(open_days))
            pit_windows[name] = (min(open_days) - 0.4, max(open_days) + 0.4, lo)
    fills = {
        name: tuple((d - 0.4, d + 0.4, v) for d, v in zip(days, values) if v is not None)
        for name, values in fill.items()
    }
    start = params.start_date
    dates = tuple(start + dt.timedelta(days=d) for d in days)
    sequence = replace(
        drawn,
        plans=plans,
        predecessors=drawn.predecessors if precedence else (),
        days=tuple(days),
        dates=dates,
        passes=tuple(passes for _ in days),
        pits=pit_windows,
        approach_fill=fills,
        falsework={},
        railings={},
        barrier=None,
        acws=float("inf"),
    )
    states = tuple(
        SiteDate(
            index=k,
            day=d,
            date=dates[k],
            built={name: plan.built(d) for name, plan in plans.items()},
            forms={name: w for name in plans if (w := plans[name].forms_on(d)) is not None},
            falsework=(),
            spoil=spoil,
            vehicles=(),
            railings=(),
            barrier=False,
            acws=False,
            passes=passes,
        )
        for k, d in enumerate(days)
    )
    return FamilySite(params, design, sequence, states, plants=())
