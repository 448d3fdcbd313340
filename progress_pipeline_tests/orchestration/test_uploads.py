"""The upload sensor's decision (``orchestration/uploads.py``) as a pure function, ticked by hand: a landing
folder modelled as names -> (bytes, fingerprint), run outcomes given explicitly. No Dagster here."""

from __future__ import annotations

import hashlib
import json

import pytest

from progress_pipeline.orchestration import uploads
from progress_pipeline.orchestration.uploads import (
    DATE,
    FAILURE,
    INPUTS,
    INPUTS_AND_DATE,
    ROLLUPS,
    SUCCESS,
    Cursor,
    Limits,
    Listing,
    ScanFile,
    decide,
    to_hash,
    with_hashes,
)


class Folder:
    """landing/<project>/scans/ as the decision sees it, plus the instance's side (partitions, outcomes)."""

    def __init__(self, limits: Limits | None = None, inputs_present: bool = True):
        self.files: dict[str, list] = {}  # name -> [bytes, fingerprint]
        self.limits = limits or Limits()
        self.cursor: Cursor | None = None
        self.known: set[str] = set()
        self.inputs_present = inputs_present
        self.outcomes: dict[str, str] = {}
        self.project_files = "project-v1"
        self.problems: tuple = ()
        self.withdrawn: frozenset[str] = frozenset()
        self.hashed: list[str] = []  # every file hashed, in order
        self._version = 0

    def write(self, name: str, data: bytes) -> None:
        self._version += 1
        self.files[name] = [data, f"fp{self._version}"]

    def touch(self, name: str) -> None:  # new mtime/ctime, same bytes
        self._version += 1
        self.files[name][1] = f"fp{self._version}"

    def delete(self, name: str) -> None:
        del self.files[name]

    def listing(self) -> Listing:
        files = tuple(ScanFile(n, n[:10], fp, len(data)) for n, (data, fp) in sorted(self.files.items()))
        return Listing(files, self.project_files, (), self.problems, self.withdrawn)

    def tick(self) -> uploads.Decision:
        listing = self.listing()
        names = to_hash(listing, self.cursor, self.limits)
        self.hashed += names
        listing = with_hashes(listing, names, lambda n: hashlib.sha256(self.files[n][0]).hexdigest())
        d = decide(
            listing,
            self.cursor,
            set(self.known),
            inputs_present=self.inputs_present,
            outcomes=self.outcomes,
            limits=self.limits,
        )
        self.known = (self.known | set(d.add_partitions)) - set(d.remove_partitions)
        self.cursor = Cursor.from_json(d.cursor.to_json())  # what the sensor stores and reads back
        return d

    def finish(self, decision: uploads.Decision, outcome: str = SUCCESS) -> None:
        for r in decision.requests:
            self.outcomes[r.run_key] = outcome


def dates(d: uploads.Decision, what: str = DATE) -> list[str]:
    return [r.partition for r in d.requests if r.what == what]


@pytest.fixture
def started() -> Folder:
    folder = Folder()
    folder.tick()  # first tick over an empty folder: nothing is history
    return folder


def test_first_tick_registers_history_without_running():
    folder = Folder()
    for day in ("2018-06-01", "2018-06-08", "2018-06-15"):
        folder.write(f"{day}_pass1.las", b"a" * 100)
        folder.write(f"{day}_pass2.laz", b"b" * 100)
    first = folder.tick()
    assert not first.requests and first.add_partitions == ("2018-06-01", "2018-06-08", "2018-06-15")
    assert "backfill" in first.skip_reason
    for _ in range(3):  # nothing happens later either: history waits for a deliberate backfill
        assert not folder.tick().requests


def test_new_complete_date_runs_once_and_only_that_date(started):
    started.write("2018-06-08_pass1.las", b"x" * 1000)
    assert not started.tick().requests  # just appeared: not known to be complete yet
    d = started.tick()
    assert dates(d) == ["2018-06-08"] and d.requests[0].run_key.startswith("2018-06-08:")
    assert "2018-06-08" in started.known
    started.finish(d)
    assert not started.tick().requests  # done: the same file seen again does nothing
    assert not started.tick().requests


def test_growing_upload_waits_until_stable(started):
    started.write("2018-06-08.las", b"y" * 10)
    started.tick()
    started.write("2018-06-08.las", b"y" * 20)
    assert not started.tick().requests
    assert dates(started.tick()) == ["2018-06-08"]


def test_date_waits_for_all_its_passes(started):
    started.write("2018-06-08_pass1.las", b"1")
    started.tick()
    started.write("2018-06-08_pass2.las", b"2")
    assert not started.tick().requests
    assert dates(started.tick()) == ["2018-06-08"]


def test_touched_file_runs_nothing_changed_file_reruns(started):
    started.write("2018-06-08.las", b"v1" * 50)
    started.tick()
    first = started.tick()
    started.finish(first)
    started.touch("2018-06-08.las")  # same bytes, new mtime (a re-upload or touch)
    started.tick()
    assert not started.tick().requests
    started.write("2018-06-08.las", b"v2" * 50)  # same size, other bytes
    started.tick()
    rerun = started.tick()
    assert dates(rerun) == ["2018-06-08"] and rerun.requests[0].run_key != first.requests[0].run_key


def test_touched_history_runs_nothing_changed_history_reruns():
    folder = Folder()
    folder.write("2018-06-01.las", b"old")
    folder.tick()  # history, hashed on the first tick
    folder.touch("2018-06-01.las")
    folder.tick()
    assert not folder.tick().requests  # history is never run automatically
    folder.write("2018-06-01.las", b"corrected")
    folder.tick()
    assert dates(folder.tick()) == ["2018-06-01"]


def test_history_beyond_the_hashing_budget_is_hashed_later_and_stays_history():
    folder = Folder(Limits(max_files_hashed_per_tick=1))
    for day in (1, 2, 3):
        folder.write(f"2018-06-0{day}.las", bytes([day]) * 10)
    folder.tick()
    assert folder.hashed == ["2018-06-01.las"]
    folder.touch("2018-06-03.las")  # touched before its bytes were known
    for _ in range(4):
        assert not folder.tick().requests
    assert sorted(set(folder.hashed)) == ["2018-06-01.las", "2018-06-02.las", "2018-06-03.las"]


def test_a_failed_date_is_retried_then_waits_and_the_roll_ups_list_it_at_once(started):
    started.write("2018-06-08.las", b"bad")
    started.tick()
    first = started.tick()
    started.finish(first, FAILURE)
    retry = started.tick()
    (request,) = [r for r in retry.requests if r.what == DATE]
    assert request.partition == "2018-06-08" and request.run_key != first.requests[0].run_key
    assert dates(retry, ROLLUPS) == [None]  # dates_missing names it at once
    started.finish(retry, FAILURE)
    after = started.tick()
    assert dates(after) == [] and dates(after, ROLLUPS) == [None]
    assert not started.tick().requests  # waits for a change
    started.write("2018-06-08.las", b"fixed")
    started.tick()
    assert dates(started.tick()) == ["2018-06-08"]


def test_changed_project_files_refresh_the_inputs_and_give_failed_dates_another_try(started):
    started.write("2018-06-08.las", b"a")
    started.tick()
    started.finish(started.tick(), FAILURE)
    started.finish(started.tick(), FAILURE)  # the retry fails too
    assert dates(started.tick()) == []  # the roll-ups only
    assert not started.tick().requests
    started.project_files = "project-v2"
    assert not started.tick().requests  # changed: act once stable
    d = started.tick()
    assert [r.what for r in d.requests] == [INPUTS, DATE] and dates(d) == ["2018-06-08"]
    started.finish(d)
    assert not started.tick().requests


def test_first_run_of_a_project_includes_its_inputs_and_other_dates_wait():
    folder = Folder(inputs_present=False)
    folder.tick()
    folder.write("2018-06-08.las", b"a")
    folder.write("2018-06-15.las", b"b")
    folder.tick()
    d = folder.tick()
    assert [(r.partition, r.what) for r in d.requests] == [("2018-06-08", INPUTS_AND_DATE)]
    assert folder.known == {"2018-06-08", "2018-06-15"}  # the waiting date is visible already
    assert not folder.tick().requests  # the inputs are not there yet: 06-15 waits
    folder.finish(d)
    folder.inputs_present = True
    assert [(r.partition, r.what) for r in folder.tick().requests] == [("2018-06-15", DATE)]


def test_work_per_tick_is_capped():
    folder = Folder(Limits(max_dates_per_tick=2))
    folder.tick()
    for day in range(1, 7):
        folder.write(f"2018-07-{day:02d}.las", bytes([day]) * 10)
    folder.tick()
    seen = []
    for _ in range(4):
        batch = dates(folder.tick())
        assert len(batch) <= 2
        seen += batch
    assert seen == [f"2018-07-{d:02d}" for d in range(1, 7)]


def test_a_removed_pass_reruns_its_date_and_a_date_without_files_leaves(started):
    started.write("2018-06-08_pass1.las", b"1")
    started.write("2018-06-08_pass2.las", b"2")
    started.write("2018-06-15.las", b"3")
    started.tick()
    started.finish(started.tick())
    started.delete("2018-06-08_pass2.las")
    started.tick()
    assert dates(started.tick()) == ["2018-06-08"]  # its passes changed
    started.delete("2018-06-15.las")
    gone = started.tick()
    assert gone.remove_partitions == ("2018-06-15",) and dates(gone, ROLLUPS) == [None]
    assert "2018-06-15" not in started.known and "2018-06-15" not in started.cursor.dates


def test_a_broken_file_is_named_and_its_date_not_run(started):
    started.write("2018-06-08_pass1.las", b"1")
    started.problems = (("2018-06-08", "scans/2018-06-08_pass2.las: broken symbolic link"),)
    started.tick()
    d = started.tick()
    assert not d.requests and any("broken symbolic link" in line for line in d.log_lines)
    assert d.remove_partitions == ()  # not gone: it waits for the file
    started.problems = ()
    assert dates(started.tick()) == ["2018-06-08"]


def test_a_withdrawn_scan_uploaded_again_is_not_run(started):
    started.write("2018-06-08.las", b"bad")
    started.withdrawn = frozenset({hashlib.sha256(b"bad").hexdigest()})
    started.tick()
    d = started.tick()
    assert not d.requests and any("withdrawn" in line for line in d.log_lines)


def test_the_cursor_is_compact_one_entry_per_date():
    folder = Folder()
    for day in range(1, 21):
        for p in range(3):
            folder.write(f"2018-07-{day:02d}_pass{p}.las", bytes([day, p]) * 10)
    folder.tick()
    text = folder.cursor.to_json()
    data = json.loads(text)
    assert len(data["dates"]) == 20 and "pass" not in text
    assert len(text) < 100 * 20  # ~80 characters a date, however many passes
    assert Cursor.from_json(text) == folder.cursor
    assert Cursor.from_json('{"v": 1, "files": {}}') is None  # an old cursor: a first tick again
