"""Input/output layer: scans (LAS/LAZ/ASCII), design meshes, tables and the project folder.

Everything returned is float64 and in metres; files are written atomically (temp file + os.replace).
"""

from __future__ import annotations

from .meshes import MESH_SUFFIXES, list_design, read_element_mesh, write_stl
from .project import load_project
from .scans import (
    SCAN_SUFFIXES,
    list_epochs,
    read_epoch,
    read_scan,
    scan_bounds,
    scan_date,
    write_las,
)
from .tables import (
    read_control_points,
    read_precedence,
    read_project_toml,
    read_schedule,
    write_csv_atomic,
)

__all__ = [
    "MESH_SUFFIXES",
    "SCAN_SUFFIXES",
    "list_design",
    "list_epochs",
    "load_project",
    "read_control_points",
    "read_element_mesh",
    "read_epoch",
    "read_precedence",
    "read_project_toml",
    "read_scan",
    "read_schedule",
    "scan_bounds",
    "scan_date",
    "write_csv_atomic",
    "write_las",
    "write_stl",
]
