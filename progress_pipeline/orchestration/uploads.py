"""What the upload sensor decides, without Dagster: ``decide(listing, cursor, ...) -> Decision``.

The sensor (``sensors.py``) is a thin wrapper: it lists ``landing/<project>/scans/`` (``observe``), hashes
what ``to_hash`` names, asks the instance how the runs it requested ended, calls ``decide`` and turns the
``Decision`` into a ``SensorResult``. Everything below is plain data, tested without Dagster.

The rules:

* **Complete upload**: a date's files (its passes) whose fingerprints (size, mtime, inode, ctime) are the
  same on two consecutive ticks. Hidden names and ``*.part`` / ``*.tmp`` are never looked at, so an uploader
  that renames ``name.las.part`` when done is seen only complete. Names that are not scans (README.md) are
  warned about and left out, as ``as_built_cloud`` leaves them out (``io.scans.scan_listing``); a broken
  symbolic link is an error naming it, and its date is not run.
* **Changed**: when a complete date's fingerprints differ from the ones its content was hashed at, its files
  are hashed (sha256, within the per-tick budget); the date runs when its content (names and hashes) differs
  from what was last run successfully. A touched file (same bytes) runs nothing; a different file with the
  same size and mtime is noticed (inode, ctime); a pass added, removed or replaced re-runs its date.
* **Outcomes**: a requested date is *done* only when its run succeeded. A failed run is retried
  ``max_retries`` times (a killed worker, a full disk), then again whenever the date's files or the project
  files change; at once, the roll-ups are requested so that ``poc_table`` lists the date as missing.
* **Gone**: a date whose files are all deleted (or withdrawn) leaves the partitions, and the roll-ups are
  requested without it.
* **History**: on the first tick (no cursor) every scan already there is history: its date is added as a
  partition, its content hashed (within budget: the rest on later ticks) and nothing is run; backfill it.
  A historical file touched later runs nothing; one whose bytes change later runs its date.
* **Project inputs** (project.toml, design/, the CSVs): when none has been materialized, the first date's
  run includes them and other dates wait; when their fingerprints change (stable over a tick), they are
  requested again (the dates then show as stale in the roll-ups; backfill to redo them), and failed dates
  get their retries back.
* Work per tick is capped (dates requested, files and bytes hashed); the rest waits for the next tick.

The cursor is compact: per date one short list (fingerprint and content digests, state, attempts), not
per file, so the sensor page stays readable.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from ..io.lake import contract_files
from ..io.scans import scan_listing

# date states
NEW, HISTORY, REQUESTED, DONE, FAILED = "new", "history", "requested", "done", "failed"
# what a request materializes
DATE, INPUTS_AND_DATE, INPUTS, ROLLUPS = "date", "inputs+date", "inputs", "rollups"
# run outcomes
SUCCESS, FAILURE, PENDING = "success", "failure", "pending"

CURSOR_VERSION = 2
_DIGEST = 12  # hex digits of the short digests the cursor keeps


@dataclass(frozen=True)
class Limits:
    max_dates_per_tick: int = 4
    max_files_hashed_per_tick: int = 16
    max_bytes_hashed_per_tick: int = 2 << 30  # sha256 runs at ~1 GB/s: well inside a tick's 60 s
    max_retries: int = 1


@dataclass(frozen=True)
class ScanFile:
    name: str
    date: str  # ISO
    fingerprint: str  # size, mtime, inode, ctime: "unchanged" without reading the file
    size: int
    sha256: str | None = None  # filled for the files ``to_hash`` names


@dataclass(frozen=True)
class Listing:
    files: tuple[ScanFile, ...]
    project_files: str = ""  # fingerprint of project.toml, design/ and the CSVs
    ignored: tuple[str, ...] = ()  # one-line warnings: names that are not scans
    problems: tuple[tuple[str, str], ...] = ()  # (date, one-line error): scans that cannot be read
    withdrawn: frozenset[str] = frozenset()  # sha256 of scans withdrawn from the lake

    def by_date(self) -> dict[str, list[ScanFile]]:
        out: dict[str, list[ScanFile]] = {}
        for f in sorted(self.files, key=lambda f: (f.date, f.name)):
            out.setdefault(f.date, []).append(f)
        return out


@dataclass
class DateState:
    seen: str = ""  # fingerprint digest at the last tick
    hashed: str = ""  # the fingerprint digest ``content`` was hashed at
    content: str = ""  # digest of the date's (name, sha256)
    handled: str = ""  # content last run successfully or taken as history ("": none)
    status: str = NEW
    requested: str = ""  # content of the last request
    attempts: int = 0  # failed runs of ``requested``
    kind: str = ""  # DATE or INPUTS_AND_DATE: what the last request materialized
    requests: int = 0  # requests made for this date: run keys are never reused (Dagster skips a known key)

    def run_key(self, date: str) -> str:
        return f"{date}:{self.requested}:{self.requests}"


@dataclass
class Cursor:
    dates: dict[str, DateState] = field(default_factory=dict)
    project_files: str = ""  # fingerprint seen at the last tick
    project_files_done: str = ""  # fingerprint last acted on

    def to_json(self) -> str:
        fields = [f.name for f in dataclasses.fields(DateState)]
        return json.dumps(
            {
                "v": CURSOR_VERSION,
                "project": [self.project_files, self.project_files_done],
                "dates": {d: [getattr(s, f) for f in fields] for d, s in sorted(self.dates.items())},
            },
            separators=(",", ":"),
        )

    @classmethod
    def from_json(cls, text: str | None) -> Cursor | None:
        """The cursor, or None (first tick) when there is none or it is of another version."""
        try:
            data = json.loads(text) if text else None
            if not isinstance(data, dict) or data.get("v") != CURSOR_VERSION:
                return None
            return cls(
                {d: DateState(*values) for d, values in data["dates"].items()},
                *data["project"],  # type: ignore[arg-type]
            )
        except (ValueError, TypeError, KeyError):
            return None

    def awaited(self) -> dict[str, str]:
        """run key -> date of the runs still awaited."""
        return {s.run_key(d): d for d, s in self.dates.items() if s.status == REQUESTED}


@dataclass(frozen=True)
class Request:
    run_key: str
    partition: str | None
    what: str  # DATE | INPUTS_AND_DATE | INPUTS | ROLLUPS


@dataclass(frozen=True)
class Decision:
    requests: tuple[Request, ...]
    add_partitions: tuple[str, ...]
    remove_partitions: tuple[str, ...]
    cursor: Cursor
    log_lines: tuple[str, ...]
    skip_reason: str


def _digest(items) -> str:
    return hashlib.sha256(json.dumps(items, separators=(",", ":")).encode()).hexdigest()[:_DIGEST]


def _fingerprint(st: os.stat_result) -> str:
    return f"{st.st_size}-{st.st_mtime_ns}-{st.st_ino}-{st.st_ctime_ns}"


# -------------------------------------------------------------------------------------- observing (I/O)


def observe(landing: Path, withdrawn: frozenset[str] = frozenset()) -> Listing:
    """The listing of a landing project folder: its scans (stat only) and its project files' fingerprint."""
    scans = landing / "scans"
    if not scans.is_dir():
        return Listing((), withdrawn=withdrawn)
    listing = scan_listing(scans)
    files, problems = [], [(Path(p.where or "").name[:10], str(p)) for p in listing.problems]
    for epoch in listing.epochs:
        for path in epoch.files:
            try:
                st = path.stat()
            except OSError as err:  # vanished since listed
                problems.append((epoch.key, f"{path}: {err.strerror or err}"))
                continue
            files.append(ScanFile(path.name, epoch.key, _fingerprint(st), st.st_size))
    items = []
    for rel in contract_files(landing):
        if not rel.startswith("scans/"):
            try:
                items.append((rel, _fingerprint((landing / rel).stat())))
            except OSError:
                items.append((rel, "gone"))
    return Listing(tuple(files), _digest(items), tuple(listing.warnings()), tuple(problems), withdrawn)


def to_hash(listing: Listing, cursor: Cursor | None, limits: Limits) -> list[str]:
    """The files to hash this tick: every file of each complete date whose content is not known at its
    current fingerprints, date by date, within the budget (at least one date, however large)."""
    names, count, size = [], 0, 0
    for date, files in listing.by_date().items():
        state = cursor.dates.get(date) if cursor else None
        fp = _digest([f.fingerprint for f in files])
        if cursor is not None and (state is None or state.seen != fp or state.hashed == fp):
            continue  # new or still changing (not complete), or already hashed at these fingerprints
        cost = sum(f.size for f in files)
        if names and (
            count + len(files) > limits.max_files_hashed_per_tick or size + cost > limits.max_bytes_hashed_per_tick
        ):
            break
        names += [f.name for f in files]
        count, size = count + len(files), size + cost
    return names


def with_hashes(listing: Listing, names: list[str], sha256: Callable[[str], str]) -> Listing:
    """``listing`` with the files ``names`` hashed. A file that vanishes or cannot be read meanwhile makes its
    date a problem for this tick (not run, not gone; the next listing shows what is left) with a log line,
    not an error out of the tick."""
    wanted, files, problems = set(names), [], list(listing.problems)
    for f in listing.files:
        if f.name in wanted:
            try:
                f = dataclasses.replace(f, sha256=sha256(f.name))
            except OSError as err:
                problems.append(
                    (f.date, f"{f.name}: {err.strerror or err} while hashing it; looked at again next tick")
                )
        files.append(f)
    return dataclasses.replace(listing, files=tuple(files), problems=tuple(problems))


# ----------------------------------------------------------------------------------------- the decision


def decide(
    listing: Listing,
    cursor: Cursor | None,
    known_partitions: set[str],
    *,
    inputs_present: bool,
    outcomes: Mapping[str, str] | None = None,
    limits: Limits | None = None,
) -> Decision:
    """This tick's requests, partition changes and new cursor. ``outcomes``: run key -> SUCCESS, FAILURE or
    PENDING for the runs the cursor awaits (``Cursor.awaited``); ``inputs_present``: whether the project's
    unpartitioned assets are materialized."""
    outcomes, limits = outcomes or {}, limits or Limits()
    by_date = listing.by_date()
    problem_dates = {d for d, _ in listing.problems}
    log = list(listing.ignored) + [text for _, text in listing.problems]
    if cursor is None:
        return _first_tick(listing, by_date, known_partitions, log)

    cur = Cursor({d: dataclasses.replace(s) for d, s in cursor.dates.items()}, *_project(cursor))
    requests: list[Request] = []

    def refresh_rollups(why: str) -> None:
        if not any(r.what == ROLLUPS for r in requests):
            requests.append(Request(f"rollups:{why}", None, ROLLUPS))

    # ------------------------------------------------------------------- how the awaited runs ended
    for date, st in sorted(cur.dates.items()):
        if st.status != REQUESTED:
            continue
        outcome = outcomes.get(st.run_key(date), PENDING)
        if outcome == SUCCESS:
            st.status, st.handled, st.attempts = DONE, st.requested, 0
        elif outcome == FAILURE:
            log.append(f"{date}: run {st.run_key(date)} failed (attempt {st.attempts + 1})")
            st.status, st.attempts = FAILED, st.attempts + 1
            refresh_rollups(f"failed:{date}:{st.requested}:{st.attempts}")

    # ----------------------------------------------------------------------------- the project files
    if listing.project_files != cur.project_files:
        cur.project_files = listing.project_files  # changed since the last tick: act once it is stable
    elif listing.project_files != cur.project_files_done:
        cur.project_files_done = listing.project_files
        if inputs_present:
            requests.append(Request(f"inputs:{listing.project_files}", None, INPUTS))
        for st in cur.dates.values():
            if st.status == FAILED:
                st.attempts = 0  # the project changed: a failed date may succeed now

    # ------------------------------------------------------------------------------------ each date
    waiting = deferred = 0
    dates_requested = 0
    inputs_in_flight = any(s.status == REQUESTED and s.kind == INPUTS_AND_DATE for s in cur.dates.values())
    for date, files in by_date.items():
        fp = _digest([f.fingerprint for f in files])
        st = cur.dates.setdefault(date, DateState())
        if fp != st.seen:
            st.seen = fp
            waiting += 1
            continue  # new or changed since the last tick: not known to be complete yet
        if date in problem_dates:
            continue  # named in the log above; runs once the file is fixed or withdrawn
        if st.hashed != fp:
            if not all(f.sha256 for f in files):
                deferred += 1
                continue  # over this tick's hashing budget
            st.hashed, st.content = fp, _digest(sorted((f.name, f.sha256) for f in files))
        if not _wants_run(st, limits):
            continue
        withdrawn = [f.name for f in files if f.sha256 in listing.withdrawn]
        if withdrawn:
            log.append(f"{date}: {', '.join(withdrawn)} was withdrawn from the lake; not run (delete it or rename it)")
            continue
        if dates_requested >= limits.max_dates_per_tick:
            deferred += 1
            continue
        if inputs_present:
            kind = DATE
        elif not inputs_in_flight:
            kind, inputs_in_flight = INPUTS_AND_DATE, True  # the project's first run in this instance
        else:
            deferred += 1  # waits until the unpartitioned assets exist
            continue
        if st.content != st.requested:
            st.attempts = 0
        st.status, st.requested, st.kind, st.requests = REQUESTED, st.content, kind, st.requests + 1
        requests.append(Request(st.run_key(date), date, kind))
        dates_requested += 1

    # ------------------------------------------------------------------------------- dates gone
    for date in sorted(set(cur.dates) - set(by_date) - problem_dates):
        del cur.dates[date]
    removed = _gone(by_date, known_partitions, problem_dates, log)
    if removed:
        refresh_rollups(f"removed:{','.join(removed)}:{_digest(sorted(f.fingerprint for f in listing.files))}")

    add = tuple(sorted(set(by_date) - known_partitions))
    reasons = []
    if waiting:
        reasons.append(f"{waiting} date(s) with an upload still in progress")
    if deferred:
        reasons.append(f"{deferred} date(s) deferred to the next tick")
    skip = "" if requests else ("; ".join(reasons) or "no new or changed scan upload")
    return Decision(tuple(requests), add, tuple(removed), cur, tuple(log), skip)


def _gone(by_date: dict, known: set[str], problem_dates: set[str], log: list[str]) -> tuple[str, ...]:
    """Partitions without scans: their files were deleted or withdrawn (partitions mirror landing's dates)."""
    removed = tuple(sorted(known - set(by_date) - problem_dates))
    log += [f"{date}: no scans of this date in landing (deleted or withdrawn); partition removed" for date in removed]
    return removed


def _project(cursor: Cursor) -> tuple[str, str]:
    return cursor.project_files, cursor.project_files_done


def _wants_run(st: DateState, limits: Limits) -> bool:
    """Whether a complete, hashed date needs a run for its content."""
    if st.status == HISTORY and not st.handled:
        st.handled = st.content  # history hashed after the first tick: still history
        return False
    if st.status == REQUESTED:
        return st.content != st.requested  # changed while its run goes: run the new content
    if st.status == FAILED:
        return st.content != st.requested or st.attempts <= limits.max_retries
    return st.content != st.handled  # new, done or history: only for content not run yet


def _first_tick(listing: Listing, by_date: dict, known: set[str], log: list[str]) -> Decision:
    """No cursor: every scan there is history (added as a partition, hashed within budget, not run)."""
    cur = Cursor(project_files=listing.project_files, project_files_done=listing.project_files)
    for date, files in by_date.items():
        fp = _digest([f.fingerprint for f in files])
        st = DateState(seen=fp, status=HISTORY)
        if all(f.sha256 for f in files):
            st.hashed = fp
            st.content = st.handled = _digest(sorted((f.name, f.sha256) for f in files))
        cur.dates[date] = st
    add = tuple(sorted(set(by_date) - known))
    removed = _gone(by_date, known, {d for d, _ in listing.problems}, log)
    skip = (
        f"first tick: {len(listing.files)} scan files already in landing registered as history ({len(add)} new date"
        " partitions); nothing run, launch a backfill to process them"
    )
    return Decision((), add, removed, cur, tuple(log), skip)
