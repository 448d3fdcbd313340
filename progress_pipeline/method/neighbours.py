"""Nearest-neighbour queries for every step: one KD-tree type, queries in space-filling-curve order.

Chosen by measurement on a 6 M-point epoch (docs/performance.md): pykdtree answers the k = 1 and k = 12
queries of the method 1.3-1.6x faster than scipy's cKDTree (both multi-threaded), small_gicp's KD-tree
is close for k = 12 but 50x slower for bounded k = 1, open3d's NearestNeighborSearch is slower than both.
Whatever the tree, the order of the queries matters more: scan points arrive in scan-line order, and
querying them in Morton (Z-curve) order keeps the tree's nodes in cache — 2-4x on its own. Results are
returned in the caller's order, so nothing downstream sees the reordering.

Falls back to cKDTree (same answers up to ties between equidistant points) when pykdtree is missing.
"""

from __future__ import annotations

import numpy as np

try:  # pragma: no cover - exercised by whichever is installed
    from pykdtree.kdtree import KDTree as _PyKDTree
except ImportError:  # pragma: no cover
    _PyKDTree = None
from scipy.spatial import cKDTree

BACKEND = "pykdtree" if _PyKDTree is not None else "scipy.cKDTree"
_MORTON_BITS = 16  # per axis; the finest grid used is extent / 2^16 (a few mm over a bridge site)


def _spread_table() -> np.ndarray:
    """For every 16-bit integer, its bits spread to every third bit (Morton interleaving), as uint64."""
    v = np.arange(1 << _MORTON_BITS, dtype=np.uint64)
    out = np.zeros_like(v)
    for bit in range(_MORTON_BITS):
        out |= ((v >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit)
    return out


_SPREAD = _spread_table()


def morton_order(points: np.ndarray, cell: float = 0.05) -> np.ndarray:
    """A permutation putting ``points`` in Z-curve order on a grid of ``cell`` (coarsened when the extent needs
    more than 16 bits per axis). Only query locality depends on it, never a result."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.intp)
    lo = points.min(axis=0)
    extent = float(np.max(points.max(axis=0) - lo))
    cell = max(cell, extent / ((1 << _MORTON_BITS) - 1), 1e-12)
    code = np.zeros(len(points), dtype=np.uint64)
    for axis in range(3):
        q = ((points[:, axis] - lo[axis]) * (1.0 / cell)).astype(np.int64)
        np.clip(q, 0, (1 << _MORTON_BITS) - 1, out=q)
        code |= _SPREAD[q] << np.uint64(axis)
    return np.argsort(code)


class Tree:
    """A KD-tree over fixed points (float64), built once, queried many times.

    ``query`` returns (distance (M,) or (M, k) float64, index intp) like cKDTree: misses beyond
    ``distance_upper_bound`` have distance inf and index ``len(points)``."""

    def __init__(self, points: np.ndarray, leafsize: int = 16):
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.n = len(self.points)
        if self.n == 0:
            self._tree = None
        elif _PyKDTree is not None:
            self._tree = _PyKDTree(self.points, leafsize=leafsize)
        else:
            self._tree = cKDTree(self.points, leafsize=leafsize, balanced_tree=False, compact_nodes=False)

    def _raw_query(self, query: np.ndarray, k: int, bound: float | None):
        if _PyKDTree is not None:
            d, i = self._tree.query(query, k=k, distance_upper_bound=bound)
            return d, i.astype(np.intp)
        d, i = self._tree.query(query, k=k, distance_upper_bound=np.inf if bound is None else bound, workers=-1)
        return d, i.astype(np.intp)

    def query(self, query: np.ndarray, k: int = 1, distance_upper_bound: float | None = None, ordered: bool = False):
        """Nearest ``k`` fixed points of each query point. ``ordered=True``: the queries are already in a
        spatially coherent order (skip the Morton sort)."""
        query = np.ascontiguousarray(query, dtype=np.float64)
        m = len(query)
        shape = (m,) if k == 1 else (m, k)
        if self._tree is None or m == 0:
            return np.full(shape, np.inf), np.full(shape, self.n, dtype=np.intp)
        if ordered or m < 50_000:
            return self._raw_query(query, k, distance_upper_bound)
        return self.query_in_order(query, morton_order(query), k, distance_upper_bound)

    def query_in_order(self, query: np.ndarray, order: np.ndarray, k: int = 1, distance_upper_bound: float | None = None):
        """``query`` with the queries visited in ``order`` (a permutation, e.g. from ``morton_order`` of an
        earlier position of the same points — ICP moves them little); results in the caller's order."""
        query = np.ascontiguousarray(query, dtype=np.float64)
        if self._tree is None or len(query) == 0:
            shape = (len(query),) if k == 1 else (len(query), k)
            return np.full(shape, np.inf), np.full(shape, self.n, dtype=np.intp)
        d_sorted, i_sorted = self._raw_query(query[order], k, distance_upper_bound)
        d = np.empty_like(d_sorted)
        i = np.empty_like(i_sorted)
        d[order] = d_sorted
        i[order] = i_sorted
        return d, i
