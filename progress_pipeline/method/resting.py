"""Which element rests on which: the design's load path, read from the meshes.

A successor *rests on* its predecessor where some of its downward faces lie on an upward face of the
predecessor: a deck on girders or on an abutment seat, a sidewalk on the deck, a parapet on the sidewalk, girders
on a pier cap. The precedence file says more than that (a wingwall before the approach slab beside it, which a
builder may well start first); rule (f) of ``rules`` reasons only along the load path: nothing stands on what is
not there.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..model import ElementMesh
from .neighbours import Tree
from .sampling import sample_triangles

FACING = 0.9  # |normal z| of a face that faces down (the successor's) or up (the predecessor's)


def resting_pairs(
    elements: Sequence[ElementMesh],
    pairs: Sequence[tuple[str, str]],
    spacing: float = 0.2,
    gap: float = 0.06,
    min_area: float = 0.05,
) -> list[tuple[str, str]]:
    """The (predecessor, successor) ``pairs`` whose successor rests on its predecessor: at least ``min_area``
    (m²) of its downward faces, sampled at ``spacing``, lie within ``gap`` above the predecessor's upward faces
    (within ``spacing`` in plan)."""
    by_name = {e.name: e for e in elements}
    sampled: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def faces(name: str, up: bool) -> np.ndarray:
        if name not in sampled:
            sampled[name] = sample_triangles(by_name[name].vertices, by_name[name].faces, spacing)
        points, normals = sampled[name]
        return points[normals[:, 2] > FACING] if up else points[normals[:, 2] < -FACING]

    out = []
    for predecessor, successor in pairs:
        if predecessor not in by_name or successor not in by_name:
            continue
        bottom, top = faces(successor, up=False), faces(predecessor, up=True)
        if len(bottom) == 0 or len(top) == 0:
            continue
        _, index = Tree(top).query(bottom, k=1, distance_upper_bound=spacing + gap)
        near = index < len(top)
        rise = bottom[near, 2] - top[index[near], 2]
        plan = np.linalg.norm(bottom[near, :2] - top[index[near], :2], axis=1)
        resting = np.count_nonzero((rise > -1e-3) & (rise <= gap) & (plan <= spacing))
        if resting * spacing**2 >= min_area:
            out.append((predecessor, successor))
    return out
