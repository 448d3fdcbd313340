"""Construction sequence of a family site: pours per element drawn from the precedence, planned and actual.

Every element is built along one direction — ``lifts`` (+z: walls, piers, abutments of a new bridge),
``across`` (from the half built first: staged halves of abutments, piers, girders, decks, approach slabs)
or ``along`` (+x or -x: parapets and sidewalks in segments, a slab span in two pours) — by a list of pours,
each raising its built fraction along that direction. A staged bridge (traffic kept on one half) has its
first stage complete before the first scan date.

Pours are tasks scheduled by a small list scheduler: a task is ready when its element's previous pour has
cured and its predecessors (abutment -> wingwall -> approach slab, supports -> girders -> deck, decks ->
sidewalk -> parapet) are complete and cured; the crews set forms, wait for the concrete, pour. The plan is
the same schedule with planned durations; the actual one adds the typical delays. Formwork stands on the
part a pour fills from the day the forms go up until they are stripped (for walls sometimes the remaining
height, or the full height from the first lift to the last).

The earthwork follows the sequence: a pit around substructure elements under construction (and the
backfill zone behind an abutment, until its wingwalls are done), backfill to sub-grade behind finished
walls, sometimes fill placed flush with an approach slab's top (access over the gap to a finished deck)
before it is formed; falsework under slab spans; railings, a temporary barrier along a staged joint, the
wearing surface at the end.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

import numpy as np

from .design import Design, Element, extent, girder_lines
from .params import P_DATES, P_DELAYS, P_EARTHWORK, P_PASS, P_SEQUENCE, stream

STAGE_ONE = -1000.0  # day of the first stage's pours (long before the first scan)
FILL_FLUSH_MAX = 0.10  # m: fill this close below an approach slab's design top counts as flush with it


@dataclass(frozen=True)
class Pour:
    day: float  # actual day of the pour
    planned: float  # planned day
    fraction: float  # built fraction along the element's direction after this pour


@dataclass(frozen=True)
class FormWindow:
    start: float  # day the forms go up
    end: float  # day they come off
    lo: float  # fraction range along the element's direction they stand on
    hi: float


@dataclass(frozen=True)
class ElementPlan:
    name: str
    direction: str  # lifts | across | along
    vector: tuple[float, float, float]
    pours: tuple[Pour, ...]
    forms: tuple[FormWindow, ...]

    def built(self, day: float) -> float:
        return max([0.0] + [p.fraction for p in self.pours if p.day <= day])

    def planned_built(self, day: float) -> float:
        return max([0.0] + [p.fraction for p in self.pours if p.planned <= day])

    def forms_on(self, day: float) -> tuple[float, float] | None:
        on = [(w.lo, w.hi) for w in self.forms if w.start <= day < w.end]
        if not on:
            return None
        return min(lo for lo, _ in on), max(hi for _, hi in on)

    @property
    def first(self) -> float:
        return min((p.day for p in self.pours), default=float("inf"))

    @property
    def complete(self) -> float:
        """Day the element is complete (inf: not within the sequence)."""
        done = [p.day for p in self.pours if p.fraction >= 1.0]
        return min(done) if done else float("inf")

    def reaches(self, fraction: float, planned: bool = False) -> float:
        """First day the built fraction exceeds ``fraction`` (inf if never)."""
        days = [(p.planned if planned else p.day) for p in self.pours if p.fraction > fraction]
        return min(days) if days else float("inf")


@dataclass(frozen=True)
class PassPlan:
    line: str  # "lane" (over the deck) | "side" (haul road beside the bridge)
    side: str  # L | R
    reverse: bool  # driving from the far end
    offset: float  # lateral jitter, m
    speed: float  # m/s


@dataclass(frozen=True)
class Sequence:
    plans: dict[str, ElementPlan]
    predecessors: tuple[tuple[str, str], ...]  # the structural DAG (element level)
    days: tuple[int, ...]  # scan days
    dates: tuple[dt.date, ...]
    passes: tuple[tuple[PassPlan, ...], ...]  # per scan date
    pits: dict[str, tuple[float, float, float]]  # element -> (from day, until day, lo fraction of its dug part)
    approach_fill: dict[str, tuple[tuple[float, float, float], ...]]  # slab -> (from, until, fill top below design top)
    falsework: dict[str, tuple[float, float]]  # slab span -> (from, until)
    railings: dict[str, float]  # parapet or deck edge ("Edge_L") -> day installed
    barrier: tuple[float, float] | None  # temporary barrier along a staged joint
    lanes_open: tuple[tuple[str, float], ...]  # (lane side, day from which the scanner may drive it)
    acws: float  # day the wearing surface is paved (inf: never within the project)
    stage_joint: float | None  # y of the staged joint


# ------------------------------------------------------------------------------------------ how each element is built


def _across_vector(design: Design) -> np.ndarray:
    return np.array([0.0, 1.0, 0.0]) if design.params.stage_side == "R" else np.array([0.0, -1.0, 0.0])


def _fraction_at(element: Element, direction: np.ndarray, coordinate: float) -> float:
    lo, hi = extent(element, direction)
    return float(np.clip((coordinate - lo) / (hi - lo), 0.02, 0.98))


def _stage_cut(design: Design, element: Element, joint: float, r: np.random.Generator) -> float:
    """The stage-1 fraction of an element built across: the joint, moved between girder lines / columns."""
    d = _across_vector(design)
    y = joint + r.uniform(-0.15, 0.15)
    if element.kind == "girders":
        lines = girder_lines(design.params)
        mids = (lines[1:] + lines[:-1]) / 2
        y = float(mids[np.argmin(np.abs(mids - y))])
    elif element.kind == "pier" and len(element.parts) > 1:
        cols = np.array([part.vertices()[:, 1].mean() for part in element.parts[:-1]])
        mids = (cols[1:] + cols[:-1]) / 2
        y = float(mids[np.argmin(np.abs(mids - y))])
    return _fraction_at(element, d, y * d[1])


def _lift_fractions(design: Design, element: Element, r: np.random.Generator) -> list[float]:
    p = design.params
    up = np.array([0.0, 0.0, 1.0])
    lo, hi = extent(element, up)
    if element.kind == "abutment":
        if r.random() < 0.35:
            return [1.0]
        joints = [-p.depth]
        if p.abutment == "cantilever":
            joints = [lo + p.footing_thickness, -p.depth]
        return [(z - lo) / (hi - lo) for z in joints] + [1.0]
    if element.kind == "pier" and len(element.parts) > 1:  # bent: columns (1 or 2 lifts), then the cap
        cap = (-p.depth - p.cap_depth - lo) / (hi - lo)
        return ([round(cap / 2 + r.uniform(-0.05, 0.05), 3)] if r.random() < 0.5 else []) + [cap, 1.0]
    n = int(r.choice([1, 2, 3], p=[0.3, 0.45, 0.25] if element.kind == "wingwall" else [0.1, 0.5, 0.4]))
    if element.kind == "pier":
        n += 1
    return [round(min(1.0, (j + 1) / n + (r.uniform(-0.06, 0.06) if j + 1 < n else 0.0)), 3) for j in range(n)]


@dataclass
class _Task:
    element: str
    index: int
    fraction: float
    lead: float  # forms up -> pour (planned), days
    strip: float  # pour -> forms off
    cure: float  # before the next pour of this element, or a successor
    wait: float  # planned idle before the forms go up
    delay: float  # added to the wait in the actual schedule
    uses_crew: bool
    forms: bool


_LEAD = {"abutment": (4, 9), "wingwall": (3, 7), "pier": (3, 6), "girders": (0, 0), "deck": (5, 12)}
_LEAD.update({"approach": (2, 5), "sidewalk": (2, 4), "parapet": (2, 5)})
_STRIP = {"abutment": (1, 3), "wingwall": (1, 3), "pier": (1, 3), "girders": (0, 0), "deck": (2, 5)}
_STRIP.update({"approach": (1, 2), "sidewalk": (1, 2), "parapet": (1, 3)})


def _delay(r: np.random.Generator) -> float:
    u = r.random()
    if u < 0.1:
        return -r.uniform(0, 2)
    if u < 0.6:
        return r.uniform(0, 2)
    if u < 0.9:
        return r.uniform(2, 8)
    return r.uniform(8, 20)


def predecessors(design: Design) -> list[tuple[str, str]]:
    """The structural precedence between elements (the DAG the schedule follows)."""
    p, els = design.params, design.elements
    letter = {end: design.end_letter(end) for end in ("start", "end")}
    pairs = []
    for end in ("start", "end"):
        ab, ap = f"Abutment_{letter[end]}", f"ApproachSlab_{letter[end]}"
        span = 1 if end == "start" else len(p.spans)
        pairs.append((ab, ap))
        pairs.append((f"Deck_Span_{span}", ap))
        for side in ("L", "R"):
            w = f"Wingwall_{letter[end]}{side}"
            if w in els:
                pairs += [(ab, w), (w, ap)]
    for k in range(1, len(p.spans) + 1):
        supports = [
            f"Abutment_{letter['start']}" if k == 1 else f"Pier_{k - 1}",
            f"Abutment_{letter['end']}" if k == len(p.spans) else f"Pier_{k}",
        ]
        first = f"Girders_Span_{k}" if p.superstructure == "girders" else f"Deck_Span_{k}"
        pairs += [(s, first) for s in supports]
        if p.superstructure == "girders":
            pairs.append((first, f"Deck_Span_{k}"))
    decks = [f"Deck_Span_{k}" for k in range(1, len(p.spans) + 1)]
    for side in ("L", "R"):
        if f"Sidewalk_{side}" in els:
            pairs += [(d, f"Sidewalk_{side}") for d in decks]
        if f"Parapet_{side}" in els:
            pairs += [(d, f"Parapet_{side}") for d in decks]
            if f"Sidewalk_{side}" in els:
                pairs.append((f"Sidewalk_{side}", f"Parapet_{side}"))
    return pairs


def _build_style(design: Design, r: np.random.Generator) -> tuple[dict, dict, float | None]:
    """Per element: direction, its vector, stage-1 fraction (staged) and the fractions of the later pours;
    and the forms mode of walls."""
    p = design.params
    staged = p.staged
    joint = None
    if staged:
        half = p.width * r.uniform(0.4, 0.6)
        joint = half if p.stage_side == "R" else p.width - half
    across = _across_vector(design)
    style, forms_mode = {}, {}
    for name, el in design.elements.items():
        stage1 = 0.0
        if el.kind in ("abutment", "pier", "girders", "deck", "approach") and staged:
            stage1 = _stage_cut(design, el, joint, r)
            style[name] = ("across", across, stage1, [1.0])
        elif el.kind in ("abutment", "pier", "wingwall"):
            if staged and el.kind == "wingwall" and el.side == p.stage_side:
                style[name] = ("lifts", np.array([0.0, 0.0, 1.0]), 1.0, [])
            else:
                style[name] = ("lifts", np.array([0.0, 0.0, 1.0]), 0.0, _lift_fractions(design, el, r))
            forms_mode[name] = str(r.choice(["lift", "remaining", "full"], p=[0.4, 0.3, 0.3]))
        elif el.kind == "girders":
            style[name] = ("across", across, 0.0, [1.0])
        elif el.kind == "deck":
            sign = 1.0 if r.random() < 0.5 else -1.0
            if p.superstructure == "slab" and p.spans[el.index - 1] > 10.0 and r.random() < 0.3:
                style[name] = ("along", np.array([sign, 0.0, 0.0]), 0.0, [round(r.uniform(0.4, 0.6), 3), 1.0])
            else:
                style[name] = ("along", np.array([sign, 0.0, 0.0]), 0.0, [1.0])
        elif el.kind == "approach":
            if r.random() < 0.25:
                style[name] = ("across", across, 0.0, [round(r.uniform(0.4, 0.6), 3), 1.0])
            else:
                style[name] = ("across", across, 0.0, [1.0])
        else:  # sidewalk, parapet: in segments along the bridge
            sign = 1.0 if r.random() < 0.5 else -1.0
            n = int(r.integers(1, 3)) if el.kind == "sidewalk" else int(r.integers(2, 5))
            cuts = [round(float(c), 3) for c in sorted(r.uniform(0.15, 0.85, n - 1))]
            done = staged and el.side == p.stage_side
            style[name] = ("along", np.array([sign, 0.0, 0.0]), 1.0 if done else 0.0, [] if done else cuts + [1.0])
    return style, forms_mode, joint


def _schedule(tasks: list[_Task], deps: dict[str, list[str]], crews: int, actual: bool) -> dict[tuple[str, int], tuple]:
    """List scheduling: (element, index) -> (forms up, pour). A task waits for its element's previous pour
    (cured), for its predecessors' last pours (cured) and for a free crew."""
    by_element: dict[str, list[_Task]] = {}
    for t in tasks:
        by_element.setdefault(t.element, []).append(t)
    done: dict[tuple[str, int], tuple[float, float]] = {}
    free = [0.0] * crews
    remaining = list(tasks)
    while remaining:
        best = None
        for order, t in enumerate(remaining):
            if t.index > 0 and (t.element, t.index - 1) not in done:
                continue
            if t.index == 0 and any((d, len(by_element[d]) - 1) not in done for d in deps.get(t.element, [])):
                continue
            ready = 0.0
            if t.index > 0:
                prev = by_element[t.element][t.index - 1]
                ready = done[(t.element, t.index - 1)][1] + prev.cure
            else:
                for d in deps.get(t.element, []):
                    last = by_element[d][-1]
                    ready = max(ready, done[(d, last.index)][1] + last.cure)
            key = (ready, order)
            if best is None or key < best[0]:
                best = (key, t)
        (ready, _), t = best
        wait = t.wait + (t.delay if actual else 0.0)
        lead = t.lead + (max(0.0, t.delay) * 0.3 if actual else 0.0)
        if t.uses_crew:
            crew = int(np.argmin(free))
            start = max(ready, free[crew]) + max(0.0, wait)
            free[crew] = start + lead + 1.0
        else:
            start = ready + max(0.0, wait)
        done[(t.element, t.index)] = (start, start + lead)
        remaining.remove(t)
    return done


def _scan_days(end: float, n: int, r: np.random.Generator) -> list[int]:
    first = r.uniform(0.0, 0.2) * end
    last = r.uniform(0.75, 1.1) * end
    for _ in range(200):
        inner = np.sort(r.uniform(first, last, n - 2))
        days = np.round(np.concatenate([[first], inner, [last]])).astype(int)
        if np.all(np.diff(days) >= 4):
            return [int(d) for d in days]
    step = max(4.0, (last - first) / (n - 1))
    return [int(round(first + k * step)) for k in range(n)]


def build_sequence(design: Design) -> Sequence:
    p = design.params
    r = stream(p.seed, P_SEQUENCE)
    style, forms_mode, joint = _build_style(design, r)
    pairs = predecessors(design)
    deps: dict[str, list[str]] = {}
    for a, b in pairs:
        deps.setdefault(b, []).append(a)
    rd = stream(p.seed, P_DELAYS)
    tasks: list[_Task] = []
    for name, (_, _, _, fractions) in style.items():
        kind = design.elements[name].kind
        for j, f in enumerate(fractions):
            tasks.append(
                _Task(
                    element=name,
                    index=j,
                    fraction=f,
                    lead=float(r.uniform(*_LEAD[kind])) if _LEAD[kind][1] else 0.0,
                    strip=float(r.uniform(*_STRIP[kind])) if _STRIP[kind][1] else 0.0,
                    cure=float(r.uniform(2, 6) if j + 1 < len(fractions) else r.uniform(3, 10)),
                    wait=float(r.uniform(0, 6)),
                    delay=float(_delay(rd)),
                    uses_crew=kind != "girders",
                    forms=kind != "girders",
                )
            )
    # elements with nothing left to build (staged first stage) constrain nobody: drop them from deps
    finished = {name for name, s in style.items() if not s[3]}
    deps = {b: [a for a in ds if a not in finished] for b, ds in deps.items()}
    crews = int(r.choice([1, 2, 3], p=[0.3, 0.5, 0.2]))
    planned = _schedule(tasks, deps, crews, actual=False)
    actual = _schedule(tasks, deps, crews, actual=True)
    t0 = min(v[0] for v in actual.values())
    planned = {k: (a - t0, b - t0) for k, (a, b) in planned.items()}
    actual = {k: (a - t0, b - t0) for k, (a, b) in actual.items()}

    plans: dict[str, ElementPlan] = {}
    by_name: dict[str, list[_Task]] = {}
    for t in tasks:
        by_name.setdefault(t.element, []).append(t)
    for name, (direction, vector, stage1, _) in style.items():
        pours = [Pour(STAGE_ONE, STAGE_ONE, stage1)] if stage1 > 0 else []
        forms = []
        mine = by_name.get(name, [])
        prev = stage1
        for t in mine:
            start, pour = actual[(name, t.index)]
            pours.append(Pour(pour, planned[(name, t.index)][1], t.fraction))
            if t.forms:
                mode = forms_mode.get(name, "lift")
                lo, hi = (prev, t.fraction) if mode == "lift" else (prev, 1.0)
                if mode == "full":
                    lo = 0.0 if t.index == 0 else prev
                    hi = 1.0
                forms.append(FormWindow(start, pour + t.strip, lo, hi))
            prev = t.fraction
        if forms_mode.get(name) == "full" and len(forms) > 1:  # set once, stripped after the last lift
            forms = [FormWindow(forms[0].start, forms[-1].end, 0.0, 1.0)]
        plans[name] = ElementPlan(name, direction, tuple(float(v) for v in vector), tuple(pours), tuple(forms))

    re = stream(p.seed, P_EARTHWORK)
    pits, approach_fill, falsework = _earthwork(design, plans, re)
    railings: dict[str, float] = {}
    for side in ("L", "R"):
        name = f"Parapet_{side}"
        if name in plans:
            if plans[name].complete <= STAGE_ONE:
                railings[name] = STAGE_ONE
            elif re.random() < 0.75:
                railings[name] = plans[name].complete + re.uniform(3, 25)
        else:
            decks_done = max(plans[n].complete for n in plans if n.startswith("Deck_Span_"))
            railings[f"Edge_{side}"] = decks_done + re.uniform(3, 20)
    every = max(pl.complete for pl in plans.values())
    acws = every + re.uniform(7, 25) if re.random() < 0.5 else float("inf")
    decks_done = max(plans[n].complete for n in plans if n.startswith("Deck_Span_"))
    if p.staged:
        first = p.stage_side
        other = "L" if first == "R" else "R"
        lanes = ((first, STAGE_ONE), (other, every + re.uniform(5, 20)))
        barrier = (STAGE_ONE, decks_done + re.uniform(3, 10))
    else:
        opened = decks_done + re.uniform(0, 3)
        lanes = (("R", opened), ("L", opened))
        barrier = None
    end = max([every, acws if np.isfinite(acws) else every] + list(railings.values())) + 5.0
    days = _scan_days(end, p.n_dates, stream(p.seed, P_DATES))
    dates = tuple(p.start_date + dt.timedelta(days=d) for d in days)
    passes = tuple(_date_passes(design, lanes, d, stream(p.seed, P_PASS, k)) for k, d in enumerate(days))
    return Sequence(
        plans=plans,
        predecessors=tuple(pairs),
        days=tuple(days),
        dates=dates,
        passes=passes,
        pits=pits,
        approach_fill=approach_fill,
        falsework=falsework,
        railings=railings,
        barrier=barrier,
        lanes_open=lanes,
        acws=float(acws),
        stage_joint=joint,
    )


def _earthwork(design: Design, plans: dict[str, ElementPlan], r: np.random.Generator):
    """Pits around substructure being built, the approach slabs' ground, falsework under slab spans."""
    p = design.params
    pits: dict[str, tuple[float, float, float]] = {}
    approach_fill: dict[str, tuple[tuple[float, float, float], ...]] = {}
    falsework: dict[str, tuple[float, float]] = {}
    for end in ("start", "end"):
        letter = design.end_letter(end)
        ab = plans[f"Abutment_{letter}"]
        walls = [plans[n] for n in (f"Wingwall_{letter}L", f"Wingwall_{letter}R") if n in plans]
        backfill = max([ab.complete] + [w.complete for w in walls]) + r.uniform(3, 10)
        todo = [pl for pl in [ab, *walls] if pl.complete > STAGE_ONE]
        if todo:
            for pl in todo:
                lo = max([pp.fraction for pp in pl.pours if pp.day <= STAGE_ONE] + [0.0])
                start = min(w.start for w in pl.forms) if pl.forms else pl.first
                pits[pl.name] = (start - r.uniform(3, 10), backfill, lo)
        slab = plans[f"ApproachSlab_{letter}"]
        states = []
        if backfill < STAGE_ONE + 1:  # everything at this end was built in stage 1
            backfill = STAGE_ONE
        forms_up = min(w.start for w in slab.forms) if slab.forms else slab.first
        cut = r.uniform(0.0, 0.25)
        states.append((backfill, forms_up, cut + p.approach_thickness))  # sub-grade (maybe cut a little deeper)
        if r.random() < 0.6:  # fill flush with the top (the old road, or access over the gap), regraded before forming
            flush_start = STAGE_ONE if (p.staged and r.random() < 0.5) else backfill
            flush_end = forms_up - r.uniform(1, 4)
            if flush_end > flush_start:
                states = [
                    (flush_start, flush_end, r.uniform(0.0, 0.02)),
                    (flush_end, forms_up, cut + p.approach_thickness),
                ]
        if r.random() < 0.2:  # a gravel base a few cm below the top, placed just before forming
            g0 = forms_up - r.uniform(2, 6)
            states = [s if s[1] <= g0 else (s[0], g0, s[2]) for s in states if s[0] < g0]
            states.append((g0, slab.complete, r.uniform(0.03, 0.08)))
        approach_fill[slab.name] = tuple((float(a), float(b), float(c)) for a, b, c in states if b > a)
    for name, pl in plans.items():
        el = design.elements[name]
        if el.kind == "pier" and pl.complete > STAGE_ONE:
            lo = max([pp.fraction for pp in pl.pours if pp.day <= STAGE_ONE] + [0.0])
            start = min(w.start for w in pl.forms) if pl.forms else pl.first
            pits[name] = (start - r.uniform(2, 8), pl.complete + r.uniform(3, 12), lo)
        if el.kind == "deck" and p.superstructure == "slab" and pl.complete > STAGE_ONE:
            start = min(w.start for w in pl.forms) if pl.forms else pl.first
            falsework[name] = (start - r.uniform(2, 6), pl.complete + r.uniform(7, 21))
    return pits, approach_fill, falsework


def lane_open(sequence: Sequence, side: str, day: float) -> bool:
    return any(s == side and day >= d for s, d in sequence.lanes_open)


def _date_passes(design: Design, lanes, day: float, r: np.random.Generator) -> tuple[PassPlan, ...]:
    p = design.params
    lines = [("lane", s) for s, d in lanes if day >= d]
    lines += [("side", s) for s in p.side_roads]
    if not lines:  # a new bridge scanned before its deck is open and no haul road drawn: one on the right
        lines = [("side", "R")]
    n = int(r.integers(1, p.passes_max + 1))
    start = int(r.integers(len(lines)))
    out = []
    for k in range(n):
        line, side = lines[(start + k) % len(lines)]
        out.append(
            PassPlan(
                line=line,
                side=side,
                reverse=bool(k % 2 == 1),
                offset=float(r.uniform(-0.35, 0.35)),
                speed=float(r.uniform(0.85, 1.15)),
            )
        )
    return tuple(out)
