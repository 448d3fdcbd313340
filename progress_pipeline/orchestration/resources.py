"""Dagster resources: the lake (storage behind one resource, so object storage can replace the folder) and
per-run pipeline settings (the ``--method`` override). No module-level state: everything is configuration."""

from __future__ import annotations

import dagster as dg
from pydantic import Field

from ..config import METHODS, ProjectConfig
from ..errors import InputError
from ..io.lake import LAKE_ENV, Lake, default_lake_root


class LakeResource(dg.ConfigurableResource):
    """The data lake. ``root`` empty means ``$PROGRESS_PIPELINE_LAKE`` or ``./data_lake`` (read when used)."""

    root: str = Field(default="", description=f"lake folder; empty: ${LAKE_ENV} or ./data_lake")

    @property
    def lake(self) -> Lake:
        return Lake(default_lake_root(self.root))


class PipelineSettings(dg.ConfigurableResource):
    """Run-level settings. ``method`` overrides project.toml's method for the run (empty: project.toml's), and
    ``coarse`` its coarse registration mode (``evaluate`` compares the modes on one project).

    It is applied where the configuration is captured, the ``registration_settings`` asset, so every
    downstream step of a date uses the same method as the settings it reads."""

    method: str = Field(default="", description="method for this run (empty: project.toml's)")
    coarse: str = Field(default="", description="coarse registration for this run (empty: project.toml's)")

    def apply(self, config: ProjectConfig) -> ProjectConfig:
        """``config`` with this run's method (an unknown method is a one-line input error)."""
        if not self.method:
            return config
        if self.method not in METHODS:
            raise InputError("--method", f"unknown method '{self.method}'; choose one of {', '.join(METHODS)}")
        return config.model_copy(update={"method": self.method})
