"""The speed machinery gives the same answers as the plain computations it replaces (issue 6)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from progress_pipeline.method.neighbours import NearestTracker, RigidNearest, Tree, morton_order
from progress_pipeline.method.point_to_plane import estimate_normals
from progress_pipeline.method.transforms import apply, from_rotation_translation, rotation_angle_deg


def cloud(n, seed=0, scale=20.0):
    rng = np.random.default_rng(seed)
    return rng.random((n, 3)) * scale


def small_motion(rng, angle_deg=0.02, shift=0.003):
    axis = rng.normal(size=3)
    rotation = Rotation.from_rotvec(np.radians(angle_deg) * axis / np.linalg.norm(axis)).as_matrix()
    return from_rotation_translation(rotation, rng.normal(size=3) * shift)


def test_morton_order_is_a_permutation():
    points = cloud(70_000)
    order = morton_order(points)
    assert np.array_equal(np.sort(order), np.arange(len(points)))


@pytest.mark.parametrize("k,bound", [(1, None), (1, 0.3), (12, None)])
def test_tree_matches_ckdtree(k, bound):
    data, queries = cloud(60_000, 1), cloud(80_000, 2)  # > 50 000 queries: the Morton path
    d, i = Tree(data).query(queries, k=k, distance_upper_bound=bound)
    d_ref, i_ref = cKDTree(data).query(queries, k=k, distance_upper_bound=np.inf if bound is None else bound)
    np.testing.assert_allclose(d, d_ref, rtol=1e-12)
    assert np.array_equal(i, i_ref)


@pytest.mark.parametrize("bound", [None, 0.25])
def test_nearest_tracker_equals_fresh_queries(bound):
    rng = np.random.default_rng(3)
    fixed, moving = cloud(40_000, 4), cloud(30_000, 5)
    tree = Tree(fixed)
    tracker = NearestTracker(tree, morton_order(moving))
    transform = np.eye(4)
    for step in range(12):
        transform = small_motion(rng, 0.2 / (step + 1), 0.02 / (step + 1)) @ transform
        current = apply(transform, moving)
        d, i = tracker.query(current, bound, transform=transform if step % 2 else None)
        d_ref, i_ref = tree.query(current, k=1, distance_upper_bound=bound)
        assert np.array_equal(i, i_ref)
        np.testing.assert_allclose(d, d_ref, rtol=1e-12)
    assert tracker.queries < 12 * len(moving)  # it did save queries


def test_nearest_tracker_through_narrowing_bounds_equals_fresh_queries_without_querying_anew():
    # ICP's stages: the bound shrinks 0.30 -> 0.15 -> 0.10 -> 0.07 m while the cloud settles. The reference of
    # the wider bound serves the narrower one: one full query for the four stages, the answers unchanged.
    rng = np.random.default_rng(11)
    fixed, moving = cloud(40_000, 12), cloud(30_000, 13)
    tree = Tree(fixed)
    tracker = NearestTracker(tree, morton_order(moving))
    transform, full = np.eye(4), 0
    for stage, bound in enumerate((0.30, 0.15, 0.10, 0.07)):
        for step in range(4):
            transform = small_motion(rng, 0.002, 0.0002) @ transform
            current = apply(transform, moving)
            before = tracker.queries
            d, i = tracker.query(current, bound, transform=transform)
            full += tracker.queries - before >= len(moving)
            d_ref, i_ref = tree.query(current, k=1, distance_upper_bound=bound)
            assert np.array_equal(i, i_ref), (stage, step)
            np.testing.assert_allclose(d, d_ref, rtol=1e-12)
    assert full == 1  # the first query only (before the narrowing: one per stage)


def test_rigid_nearest_equals_fresh_queries_and_reports_changes():
    rng = np.random.default_rng(6)
    fixed, moving = cloud(40_000, 7), cloud(30_000, 8)
    moving = moving[morton_order(moving)]
    tree = Tree(fixed)
    tracker = RigidNearest(tree, moving)
    transform, previous, incremental = np.eye(4), None, 0
    for step in range(12):
        transform = small_motion(rng, 0.2 / (step + 1), 0.02 / (step + 1)) @ transform
        rows, old = tracker.update(transform)
        _, i_ref = tree.query(apply(transform, moving), k=1)
        assert np.array_equal(tracker.nearest, i_ref)
        if rows is not None:
            incremental += 1
            changed = np.flatnonzero(tracker.nearest != previous)
            assert np.array_equal(np.sort(rows), changed)
            assert np.array_equal(old, previous[rows])
        previous = tracker.nearest.copy()
    assert incremental > 0  # the change reports were exercised, not only full refreshes


def test_estimate_normals_match_eigh():
    rng = np.random.default_rng(9)
    xy = rng.random((60_000, 2)) * 10
    points = np.column_stack([xy, 0.2 * xy[:, 0] + rng.normal(0, 0.01, len(xy))])  # a noisy tilted plane
    points = np.vstack([points, rng.random((5_000, 3)) * 10])  # and clutter
    subset = np.sort(rng.choice(len(points), 20_000, replace=False))
    normals, planarity = estimate_normals(points, subset=subset)
    _, idx = cKDTree(points).query(points[subset], k=12)
    nbrs = points[idx]
    centred = nbrs - nbrs.mean(axis=1, keepdims=True)
    eigval, eigvec = np.linalg.eigh(np.einsum("nki,nkj->nij", centred, centred) / 12)
    np.testing.assert_allclose(planarity, 1 - eigval[:, 0] / np.maximum(eigval[:, 1], 1e-18), atol=1e-9)
    planar = planarity > 0.05
    dots = np.abs(np.einsum("ij,ij->i", normals[planar], eigvec[planar, :, 0]))
    assert np.all(dots > 1 - 1e-9)


def test_estimate_normals_are_the_same_whatever_the_blocks_and_threads(monkeypatch):
    # Blocks run on two threads: each point's normal must come out bit for bit as from one block.
    import progress_pipeline.method.point_to_plane as ptp

    rng = np.random.default_rng(10)
    xy = rng.random((90_000, 2)) * 10
    points = np.column_stack([xy, np.sin(xy[:, 0]) + rng.normal(0, 0.01, len(xy))])
    subset = np.sort(rng.choice(len(points), 70_000, replace=False))
    together = estimate_normals(points, subset=subset)
    monkeypatch.setattr(ptp, "NORMALS_CHUNK", 7_000)
    monkeypatch.setattr(ptp, "PARALLEL_BLOCK", 1_000)
    apart = estimate_normals(points, subset=subset)
    assert np.array_equal(together[0], apart[0]) and np.array_equal(together[1], apart[1])


def test_rotation_angle_is_accurate_for_tiny_angles():
    for deg in (1e-7, 5e-7, 2e-6, 0.5, 90.0, 179.0):
        t = from_rotation_translation(
            Rotation.from_rotvec(np.radians(deg) * np.array([0.6, 0.0, 0.8])).as_matrix(), np.zeros(3)
        )
        assert rotation_angle_deg(t) == pytest.approx(deg, rel=1e-9)
