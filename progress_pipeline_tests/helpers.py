"""Test helpers other test modules share: box meshes and tiny project folders."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from progress_pipeline.io.meshes import write_stl

# The 12 triangles of a box over its 8 corners (corner i has bit 0 -> x max, bit 1 -> y max,
# bit 2 -> z max), wound counter-clockwise seen from outside so normals point outward.
_BOX_FACES = np.array(
    [
        [0, 2, 3], [0, 3, 1],  # z min (bottom), normal -z
        [4, 5, 7], [4, 7, 6],  # z max (top), normal +z
        [0, 1, 5], [0, 5, 4],  # y min, normal -y
        [2, 6, 7], [2, 7, 3],  # y max, normal +y
        [0, 4, 6], [0, 6, 2],  # x min, normal -x
        [1, 3, 7], [1, 7, 5],  # x max, normal +x
    ],
    dtype=np.int64,
)


def box_mesh(min_corner, max_corner) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (8, 3) float64, faces (12, 3) int64) of an axis-aligned box, outward normals."""
    lo = np.asarray(min_corner, dtype=np.float64)
    hi = np.asarray(max_corner, dtype=np.float64)
    bits = (np.arange(8)[:, None] >> np.arange(3)) & 1
    vertices = np.where(bits == 1, hi, lo)
    return vertices, _BOX_FACES.copy()


def write_box_stl(path: Path, min_corner, max_corner) -> Path:
    """Write a 12-triangle box as binary STL (float32: use corners exactly representable in float32)."""
    vertices, faces = box_mesh(min_corner, max_corner)
    write_stl(Path(path), vertices, faces)
    return Path(path)
