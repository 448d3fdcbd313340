"""Nearest-neighbour queries for every step: one KD-tree type, queries in space-filling-curve order.

Chosen by measurement on a 6 M-point epoch (docs/performance.md): pykdtree answers the k = 1 and k = 12
queries of the method 1.3-1.6x faster than scipy's cKDTree (both multi-threaded), small_gicp's KD-tree
is close for k = 12 but 50x slower for bounded k = 1, open3d's NearestNeighborSearch is slower than both.
Whatever the tree, the order of the queries matters more: scan points arrive in scan-line order, and
querying them in Morton (Z-curve) order keeps the tree's nodes in cache — 2-4x on its own. Results are
returned in the caller's order, so nothing downstream sees the reordering.

Falls back to cKDTree (same answers up to ties between equidistant points) when pykdtree is missing.
``Tree`` is the index for every nearest-neighbour query; radius and pair queries, which pykdtree does not
offer, go through ``radius_index`` (scipy's cKDTree), so every KD-tree of the package is made here.
"""

from __future__ import annotations

import numpy as np

try:  # pragma: no cover - exercised by whichever is installed
    from pykdtree.kdtree import KDTree as _PyKDTree
except ImportError:  # pragma: no cover
    _PyKDTree = None
from scipy.spatial import cKDTree

from .arrays import column_max, column_min
from .transforms import apply, rotation_angle

BACKEND = "pykdtree" if _PyKDTree is not None else "scipy.cKDTree"


def radius_index(points: np.ndarray, sliding_midpoint: bool = False) -> cKDTree:
    """A KD-tree for radius (``query_ball_point``) and pair (``query_pairs``) queries. ``sliding_midpoint``:
    no median splits (faster to build over points on planes; the answers are the same)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    if sliding_midpoint:
        return cKDTree(points, balanced_tree=False, compact_nodes=False)
    return cKDTree(points)


MORTON_MIN = 50_000  # fewer queries than this go in the caller's order (sorting them would cost more)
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
    lo = column_min(points)
    extent = float(np.max(column_max(points) - lo))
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
        if ordered or m < MORTON_MIN:
            return self._raw_query(query, k, distance_upper_bound)
        return self.query_in_order(query, morton_order(query), k, distance_upper_bound)

    def query_in_order(
        self, query: np.ndarray, order: np.ndarray, k: int = 1, distance_upper_bound: float | None = None
    ):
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


class NearestTracker:
    """The nearest fixed point of every point of a moving cloud, iteration after iteration (ICP), exactly as
    a fresh ``Tree.query`` each time would give it, with a fraction of the queries.

    At a reference position the nearest (d1) and second-nearest (d2) fixed points of every moving point are
    queried (within ``bound + slack``). A point displaced by ``moved`` since then is provably still nearest
    to the same fixed point while d1 + 2 moved < d2 (triangle inequality), and provably has nothing within
    ``bound`` while d1 is beyond ``bound + slack`` and moved < slack; only the others are queried again.
    Late ICP iterations move the cloud by micrometres, so nearly every point is settled; when more than
    ``refresh`` of them are not (early iterations, a new ``bound``), the reference is taken anew.
    When the caller passes the rigid ``transform`` that produced ``current`` (from fixed moving points),
    displacements are bounded from the change of transform (2 sin(angle / 2) * radius + centroid shift)
    instead of measured point by point. The fixed points must be distinct (duplicates make d1 = d2:
    nothing settles, still correct).

    ``order``: the Morton order of the moving points (queries in cache-friendly order)."""

    def __init__(self, tree: Tree, order: np.ndarray, slack: float = 0.02, refresh: float = 0.25):
        self.tree, self.order, self.slack, self.refresh = tree, order, slack, refresh
        self.reference = None
        self.bound = None
        self.queries = 0  # moving points queried, for the record

    def _reach(self, bound):
        return np.inf if bound is None else bound + self.slack

    def _refresh(self, current: np.ndarray, bound, transform) -> None:
        reach = self._reach(bound)
        k = 2 if self.tree.n >= 2 else 1
        upper = None if bound is None else reach
        d, i = self.tree.query_in_order(current, self.order, k=k, distance_upper_bound=upper)
        if k == 1:
            d, i = d[:, None], i[:, None]
            d = np.hstack([d, np.full_like(d, np.inf)])
        self.reference, self.bound = current, bound
        self.d1, self.d2, self.nearest = d[:, 0], np.minimum(d[:, 1], reach), i[:, 0]
        self.has = np.isfinite(self.d1)
        self.margin = self.d2 - self.d1 - 1e-9  # settled while 2 * moved < margin
        self.transform = None if transform is None else np.array(transform, dtype=np.float64)
        if transform is not None:
            self.centre = np.einsum("ij->j", current) / max(len(current), 1)
            offset = current - self.centre
            self.radius = np.sqrt(np.einsum("ij,ij->i", offset, offset))
        self.queries += len(current)

    def _narrow(self, bound: float) -> None:
        """The reference under a smaller ``bound`` (ICP's next stage), without querying: the nearest and second
        nearest fixed points within the old reach are those within the new one, where they lie within it."""
        reach = self._reach(bound)
        self.has = self.has & (self.d1 < reach)
        self.d1 = np.where(self.has, self.d1, np.inf)
        self.d2 = np.minimum(self.d2, reach)
        self.margin = self.d2 - self.d1 - 1e-9
        self.bound = bound

    def _moved(self, current: np.ndarray, transform) -> np.ndarray:
        if transform is not None and self.transform is not None:
            return _motion_bound(transform, self.transform, self.centre, self.radius)
        delta = current - self.reference
        return np.sqrt(np.einsum("ij,ij->i", delta, delta))

    def query(
        self, current: np.ndarray, bound: float | None = None, transform: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(distance, index) of the nearest fixed point of each row of ``current``; beyond ``bound`` (strict):
        distance inf and index ``tree.n``, as ``Tree.query(current, distance_upper_bound=bound)``.
        ``transform``: see the class."""
        n = len(current)
        if self.reference is not None and len(current) == len(self.reference) and _narrower(bound, self.bound):
            self._narrow(bound)
        fresh = self.reference is None or bound != self.bound or len(current) != len(self.reference)
        if not fresh:
            moved2 = 2.0 * self._moved(current, transform)
            settled_hit = self.has & (moved2 < self.margin)
            if bound is None:
                unsettled = np.flatnonzero(~settled_hit)
            else:
                unsettled = np.flatnonzero(~(settled_hit | (~self.has & (moved2 < 2.0 * self.slack - 2e-9))))
            fresh = len(unsettled) > self.refresh * n
        if fresh:
            self._refresh(current, bound, transform)
            unsettled = np.zeros(0, dtype=np.intp)
            settled_hit = self.has
        index = np.where(settled_hit, self.nearest, self.tree.n)
        if len(unsettled):
            index[unsettled] = self.tree.query(current[unsettled], k=1, distance_upper_bound=bound)[1]
            self.queries += len(unsettled)
        hit = np.flatnonzero(index < self.tree.n)
        delta = current[hit] - self.tree.points[index[hit]]
        dist2 = delta[:, 0] * delta[:, 0] + delta[:, 1] * delta[:, 1] + delta[:, 2] * delta[:, 2]
        distance = np.full(n, np.inf)
        distance[hit] = np.sqrt(dist2)
        if bound is not None:
            beyond = hit[dist2 >= bound * bound]
            distance[beyond] = np.inf
            index[beyond] = self.tree.n
        return distance, index


def _narrower(new, old) -> bool:
    """A bound strictly inside the one before (None: unbounded)."""
    return new is not None and (old is None or new < old)


class RigidNearest:
    """``NearestTracker`` for a rigid cloud: the moving points are fixed, each call gives a transform, and
    only the points that may have a new nearest fixed point are moved and queried (``current`` is never
    formed for the whole cloud between refreshes). Each call returns the rows whose nearest changed since
    the previous call, so a caller can keep sums over the pairs up to date. ``moving`` must be in a
    spatially coherent order (``morton_order``); unbounded queries (every closest point, as ICP wants)."""

    def __init__(self, tree: Tree, moving: np.ndarray, refresh: float = 0.25):
        self.tree, self.moving, self.refresh = tree, moving, refresh
        self.nearest = None  # (n,) nearest fixed index under the last transform
        self.transform = None  # the reference transform
        self.queries = 0

    def _refresh(self, transform: np.ndarray) -> None:
        current = apply(transform, self.moving)
        if self.tree.n >= 2:
            d, i = self.tree.query(current, k=2, ordered=True)
            self.margin = d[:, 1] - d[:, 0] - 1e-9  # settled while 2 * moved < margin
            self.reference_nearest = i[:, 0]
        else:
            self.margin = np.full(len(current), np.inf)
            self.reference_nearest = self.tree.query(current, k=1, ordered=True)[1]
        self.transform = np.array(transform, dtype=np.float64)
        self.centre = np.einsum("ij->j", current) / max(len(current), 1)
        offset = current - self.centre
        self.radius = np.sqrt(np.einsum("ij,ij->i", offset, offset))
        self.unsettled = np.zeros(len(current), dtype=bool)
        self.queries += len(current)

    def update(self, transform: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Nearest fixed points under ``transform`` (in ``self.nearest``). Returns (rows, previous indices)
        of the rows whose nearest changed, or (None, None) when every row was recomputed."""
        n = len(self.moving)
        if self.transform is not None:
            moved2 = 2.0 * _motion_bound(transform, self.transform, self.centre, self.radius)
            unsettled_mask = moved2 >= self.margin
            unsettled = np.flatnonzero(unsettled_mask)
            if len(unsettled) <= self.refresh * n:
                previous = self.nearest
                new = self.reference_nearest.copy()
                if len(unsettled):
                    new[unsettled] = self.tree.query(apply(transform, self.moving[unsettled]), k=1, ordered=True)[1]
                    self.queries += len(unsettled)
                touched = np.flatnonzero(unsettled_mask | self.unsettled)  # rows that may differ from the previous call
                self.unsettled = unsettled_mask
                rows = touched[new[touched] != previous[touched]]
                old = previous[rows]
                self.nearest = new
                return rows, old
        self._refresh(transform)
        self.nearest = self.reference_nearest.copy()
        return None, None


def _motion_bound(transform: np.ndarray, reference: np.ndarray, centre: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Upper bound on how far each point (at ``radius`` from ``centre`` under ``reference``) moved when the
    rigid transform changed from ``reference`` to ``transform``: 2 sin(angle / 2) |p - centre| + |centre
    shift|, with a relative 1e-12 of slack for rounding."""
    change = np.asarray(transform, dtype=np.float64) @ np.linalg.inv(reference)
    angle = rotation_angle(change)
    shift = np.linalg.norm(change[:3, :3] @ centre + change[:3, 3] - centre)
    return (2.0 * np.sin(angle / 2.0) * (1 + 1e-12)) * radius + (shift + 1e-12)
