"""Progress bars for the command line: on stderr, and only when stderr is a terminal.

Scripts, CI and Dagster runs (stderr is a pipe or a file) see nothing, so the CLI contract holds: the
result on stdout, or one line on stderr on failure.

    for date in progress(dates, "report"):           # any iterable
        ...

    with DateProgress(len(project.epochs)) as bar:   # adapter for run_project(..., on_date=bar)
        result = run_project(project, on_date=bar)
        # a finer-grained pipeline may also call bar.stage("register") between stages
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")


def interactive(stream=None) -> bool:
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # closed or replaced streams
        return False


def progress(iterable: Iterable[T], desc: str, total: int | None = None, unit: str = "date") -> Iterator[T]:
    """``iterable`` wrapped in a tqdm bar on stderr; a plain pass-through when stderr is not a terminal."""
    if total is None:
        try:
            total = len(iterable)  # type: ignore[arg-type]
        except TypeError:
            total = None
    return iter(
        tqdm(
            iterable,
            desc=desc,
            total=total,
            unit=unit,
            file=sys.stderr,
            disable=not interactive(),
            leave=False,
            dynamic_ncols=True,
        )
    )


class DateProgress:
    """A callable for ``run_project(on_date=...)``: one step per scan date, the date (and stage) as postfix.

    Call it with each date as it starts; ``stage(name)`` shows the stage within the date. ``close()`` (or
    leaving the ``with`` block) finishes the bar. Silent when stderr is not a terminal."""

    def __init__(self, total: int, desc: str = "scan dates"):
        self._started = 0
        self._date = ""
        self._bar = tqdm(
            total=total,
            desc=desc,
            unit="date",
            file=sys.stderr,
            disable=not interactive(),
            leave=False,
            dynamic_ncols=True,
        )

    def __call__(self, date: str) -> None:
        if self._started:
            self._bar.update(1)  # the previous date is done
        self._started += 1
        self._date = str(date)
        self._bar.set_postfix_str(self._date)

    def stage(self, name: str, date: str | None = None) -> None:
        if date is not None and date != self._date:
            self(date)
        self._bar.set_postfix_str(f"{self._date} {name}".strip())

    def close(self) -> None:
        if self._started:
            self._bar.update(1)
            self._started = 0
        self._bar.close()

    def __enter__(self) -> DateProgress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
