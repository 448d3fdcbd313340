"""Step 3: nearest-neighbour matching. For each query point, its nearest target point, kept when closer than the
threshold (report 4.1.2.1: 7 cm = scanner noise + construction tolerance). The target's KD-tree is built once
(``neighbours.Tree``: pykdtree, queries in Morton order)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .neighbours import Tree


@dataclass(frozen=True)
class Matches:
    query_index: np.ndarray  # (M,) indices into the query points
    target_index: np.ndarray  # (M,) index of each one's nearest target point
    distance: np.ndarray  # (M,) metres

    def __len__(self) -> int:
        return len(self.query_index)


class NeighbourIndex:
    """A KD-tree over a fixed cloud, built once and queried by every step that needs it."""

    def __init__(self, points: np.ndarray):
        self.points = points
        self.tree = Tree(points)

    def nearest_within(self, query: np.ndarray, threshold: float) -> Matches:
        if len(self.points) == 0 or len(query) == 0:
            empty = np.zeros(0, dtype=np.int64)
            return Matches(empty, empty, np.zeros(0))
        distance, index = self.tree.query(query, k=1, distance_upper_bound=threshold)
        hit = np.isfinite(distance) & (distance < threshold)
        return Matches(np.flatnonzero(hit), index[hit].astype(np.int64), distance[hit])


def match_within(query: np.ndarray, target: np.ndarray, threshold: float) -> Matches:
    """One-off matching (builds a tree over ``target``)."""
    return NeighbourIndex(target).nearest_within(query, threshold)
