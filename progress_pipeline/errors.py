"""Error types. Each carries the file (or item) at fault and the problem; the CLI prints str(err) as one line."""

from __future__ import annotations

from pathlib import Path


class PipelineError(Exception):
    """Base class: ``where`` names the file or item, ``problem`` says what is wrong with it."""

    def __init__(self, where: str | Path | None, problem: str):
        self.where = str(where) if where is not None else None
        self.problem = problem
        super().__init__(str(self))

    def __str__(self) -> str:
        return f"{self.where}: {self.problem}" if self.where else self.problem


class InputError(PipelineError):
    """An input file is missing, unreadable or inconsistent with the rest of the project."""


class ConfigError(InputError):
    """project.toml (or a parameter) has an unknown key or a bad value."""


class RegistrationError(PipelineError):
    """A scan date could not be registered to the design trustworthily; that date yields no POC."""
