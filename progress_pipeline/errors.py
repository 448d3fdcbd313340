"""Error types. Each carries the file (or item) at fault and the problem; the CLI prints str(err) as one line."""

from __future__ import annotations

import re
from pathlib import Path

# Control characters (a newline in a file name, a tab, an escape sequence) would split or garble the one line.
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")


def one_line(text: str) -> str:
    """``text`` with every control character escaped as Python would write it (``\\n``, ``\\x1b``): a file
    named ``a\\nb.las`` can never split an error over two lines, and the name stays recognisable."""
    return _CONTROL.sub(lambda m: m.group().encode("unicode_escape").decode("ascii"), text)


class PipelineError(Exception):
    """Base class: ``where`` names the file or item, ``problem`` says what is wrong with it."""

    def __init__(self, where: str | Path | None, problem: str):
        self.where = str(where) if where is not None else None
        self.problem = problem
        super().__init__(str(self))

    def __str__(self) -> str:
        return one_line(f"{self.where}: {self.problem}" if self.where else self.problem)


class InputError(PipelineError):
    """An input file is missing, unreadable or inconsistent with the rest of the project."""


class ConfigError(InputError):
    """project.toml (or a parameter) has an unknown key or a bad value."""


class RegistrationError(PipelineError):
    """A scan date could not be registered to the design trustworthily; that date yields no POC."""


class LakeError(PipelineError):
    """The data lake cannot do what was asked: a file cannot be written (disk full), a project is busy, a
    partition key is not a date."""


class LakeBusy(LakeError):
    """Another run holds the project's lock in this lake."""
