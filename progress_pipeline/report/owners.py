"""What owners' tools read back: ``progress.ifc`` and ``issues.bcf`` for an IFC design, ``schedule_update.csv``
for a task schedule (IFC work schedule, P6, MS Project)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ..io.tables import write_csv_atomic
from ..model import Project

FILES = ("progress.ifc", "issues.bcf", "schedule_update.csv")


def write_owner_exports(poc: pd.DataFrame, project: Project, directory: Path) -> dict[str, Path]:
    """The owner files that apply to ``project`` into ``directory``: name -> path (none for a mesh design with a
    schedule.csv)."""
    from .bcf import write_issues_bcf
    from .ifc_progress import write_progress_ifc
    from .schedule_update import schedule_update

    directory = Path(directory)
    written = {}
    if project.design_source is not None and project.design_source.kind == "ifc":
        written["progress.ifc"] = write_progress_ifc(poc, project, directory / "progress.ifc")
        write_issues_bcf(poc, project, directory / "issues.bcf")
        written["issues.bcf"] = directory / "issues.bcf"
    if project.tasks:
        write_csv_atomic(schedule_update(poc, project), directory / "schedule_update.csv")
        written["schedule_update.csv"] = directory / "schedule_update.csv"
    return written
