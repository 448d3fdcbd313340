"""The local search before a date's fine step (``method/local_search.py``, issue 14) on a synthetic scene with
a known answer: a walled pit with a slab and a wall across it (every direction pinned), sampled as the design,
scanned as the same surfaces resampled with 1 cm noise on open ground, the scan moved by a known drift."""

from __future__ import annotations

import dataclasses
import threading
import types

import numpy as np
import pytest

from progress_pipeline.config import BasinConfig, GateConfig
from progress_pipeline.errors import RegistrationError
from progress_pipeline.method import local_search
from progress_pipeline.method.point_to_plane import estimate_normals
from progress_pipeline.method.transforms import from_rotation_translation, pose_gap, rotation_z


def _faces(rng, spacing: float):
    """Points and outward normals of a 12 x 8 m pit with 2 m walls, a slab 0.5 m up at one end and a wall
    across it."""
    out_p, out_n = [], []

    def plane(origin, u, v, nu, nv, normal):
        n = int(nu * nv / spacing**2)
        a, b = rng.uniform(0, nu, n), rng.uniform(0, nv, n)
        out_p.append(np.asarray(origin) + np.outer(a, u) + np.outer(b, v))
        out_n.append(np.tile(normal, (n, 1)))

    x, y, z = np.eye(3)
    plane([0, 0, 0], y, z, 8, 2, x)  # wall faces looking into the pit
    plane([12, 0, 0], y, z, 8, 2, -x)
    plane([0, 0, 0], x, z, 12, 2, y)
    plane([0, 8, 0], x, z, 12, 2, -y)
    plane([1, 1, 0.5], x, y, 4, 6, z)  # a slab
    plane([7, 2, 0], y, z, 4, 1.5, x)  # a wall across, and its tops
    plane([7, 2, 1.5], x, y, 0.4, 4, z)
    plane([7.4, 2, 0], y, z, 4, 1.5, -x)
    return np.vstack(out_p), np.vstack(out_n)


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(14)
    design_points, design_normals = _faces(rng, 0.05)
    scan, _ = _faces(rng, 0.08)
    ground = np.column_stack([rng.uniform(-4, 16, 40_000), rng.uniform(-4, 12, 40_000), np.zeros(40_000)])
    scan = np.vstack([scan, ground]) + rng.normal(0, 0.01, (len(scan) + len(ground), 3))
    return local_search.BasinDesign(design_points, design_normals, 0.2), scan


def _drifted(scan, shift, heading):
    """The scan as a drift would move it (about the pit's centre), and the true scan -> design pose."""
    centre = np.array([6.0, 4.0, 0.0])
    turn = rotation_z(heading)
    move = from_rotation_translation(turn, centre - turn @ centre + np.asarray(shift))
    return scan @ move[:3, :3].T + move[:3, 3], np.linalg.inv(move)


@pytest.mark.parametrize(
    "shift, heading",
    [((0.25, 0.0, 0.0), 0.0), ((0.0, 0.0, 0.5), 0.0), ((-0.7, 0.6, 0.3), 0.0), ((0.0, 0.0, 0.0), 2.0)],
    ids=["25cm-x", "50cm-z", "1m-diagonal", "2deg"],
)
def test_the_search_finds_a_drift_within_its_range_to_2_cm(scene, shift, heading):
    design, scan = scene
    moved, truth = _drifted(scan, shift, heading)
    found = local_search.search(design, moved, np.eye(4), BasinConfig(), keep_start=0.15)
    error, degrees = pose_gap(truth, found.best, design.corners)
    assert error < 0.02 and degrees < 0.1
    assert not found.at_edge
    np.testing.assert_allclose(found.start, found.best)  # moved farther than keep_start: the fine step starts there


def test_the_search_leaves_a_start_already_within_keep_start_as_it_was(scene):
    design, scan = scene
    moved, _ = _drifted(scan, (0.05, 0.0, 0.0), 0.0)
    found = local_search.search(design, moved, np.eye(4), BasinConfig(), keep_start=0.15)
    np.testing.assert_array_equal(found.start, np.eye(4))
    assert 0.03 < found.moved_m < 0.07


def test_a_drift_beyond_the_searched_range_is_refused_with_one_line(scene):
    design, scan = scene
    moved, _ = _drifted(scan, (0.0, 0.0, 0.0), 5.0)  # 5 deg of heading, 3 deg searched
    found = local_search.search(design, moved, np.eye(4), BasinConfig(), keep_start=0.15)
    assert found.at_edge
    with pytest.raises(RegistrationError) as refused:
        local_search.judge(found, found.best, design.corners, BasinConfig(), GateConfig(), "scan date 2025-05-19")
    message = str(refused.value)
    assert message.startswith("scan date 2025-05-19: the scan sits") and message.endswith("date not measured")
    assert refused.value.figures["gate_at_edge"] is True


def test_a_fine_pose_that_agrees_neither_with_the_search_nor_the_other_start_is_refused(scene):
    design, scan = scene
    moved, _ = _drifted(scan, (0.3, 0.0, 0.0), 0.0)
    found = local_search.search(design, moved, np.eye(4), BasinConfig(), keep_start=0.15)
    slid = from_rotation_translation(np.eye(3), [0.0, 0.4, 0.0]) @ found.best  # a local minimum 0.4 m off
    other = from_rotation_translation(np.eye(3), [0.0, -0.3, 0.0]) @ found.best
    with pytest.raises(RegistrationError, match="no two estimates of the pose agree; date not measured"):
        local_search.judge(found, slid, design.corners, BasinConfig(), GateConfig(), "d", second=(other, 0.5, 0.5))
    figures = local_search.judge(found, found.best, design.corners, BasinConfig(), GateConfig(), "d")
    assert figures["gate_fine_vs_search_m"] == 0.0


def _corridor(rng, spacing: float, length: float = 30.0, end: float = 0.0):
    """Points and normals of two 2 m walls 4 m apart along x, their tops and a 0.5 m slab between them: nothing
    faces along x, so nothing pins a pose along the corridor; with ``end``, a wall that high closes it at x =
    ``length`` (a deck's end, an end panel's face)."""
    out_p, out_n = [], []

    def plane(origin, u, v, nu, nv, normal):
        n = int(nu * nv / spacing**2)
        a, b = rng.uniform(0, nu, n), rng.uniform(0, nv, n)
        out_p.append(np.asarray(origin, float) + np.outer(a, u) + np.outer(b, v))
        out_n.append(np.tile(normal, (n, 1)))

    x, y, z = np.eye(3)
    plane([0, 0, 0], x, z, length, 2, y)
    plane([0, 0, 2], x, y, length, 0.3, z)
    plane([0, 4, 0], x, z, length, 2, -y)
    plane([0, 3.7, 2], x, y, length, 0.3, z)
    plane([0, 1, 0.5], x, y, length, 2, z)
    if end:
        plane([length, 0, 0], y, z, 4, end, -x)
    return np.vstack(out_p), np.vstack(out_n)


def test_a_pose_moved_along_a_direction_no_wall_pins_is_refused():
    """Along the corridor no face tells where the scan sits, so only the coarse pose does: a pose there is
    accepted, one 0.3 m along the corridor from it is refused (whatever found it)."""
    rng = np.random.default_rng(7)
    design = local_search.BasinDesign(*_corridor(rng, 0.05), 0.2)
    scan, _ = _corridor(rng, 0.08)
    ground = np.column_stack([rng.uniform(-5, 35, 40_000), rng.uniform(-6, 10, 40_000), np.zeros(40_000)])
    scan = np.vstack([scan, ground]) + rng.normal(0, 0.01, (len(scan) + len(ground), 3))
    found = local_search.search(design, scan, np.eye(4), BasinConfig(), keep_start=0.15)

    def judged(pose):
        return local_search.judge(
            dataclasses.replace(found, best=pose, start=np.eye(4)),
            pose,
            design.corners,
            BasinConfig(),
            GateConfig(),
            "d",
        )

    figures = judged(np.eye(4))
    assert figures["gate_wall_pin"] < GateConfig().min_pin and figures["gate_unpinned_move_m"] < 0.01
    with pytest.raises(RegistrationError, match="walls do not pin the pose .* date not measured$") as refused:
        judged(from_rotation_translation(np.eye(3), [0.3, 0.0, 0.0]))
    assert abs(refused.value.figures["gate_unpinned_move_m"] - 0.3) < 0.01
    across = judged(from_rotation_translation(np.eye(3), [0.0, 0.03, 0.0]))  # across it the walls pin the pose
    assert across["gate_unpinned_move_m"] < 0.01


@pytest.fixture(scope="module")
def closed_corridor():
    """The corridor closed at one end by a 0.5 m wall, scanned 0.3 m along it from where the coarse pose (the
    identity) puts it; the search around the coarse pose."""
    rng = np.random.default_rng(7)
    design = local_search.BasinDesign(*_corridor(rng, 0.05, end=0.5), 0.2)
    scan, _ = _corridor(rng, 0.08, end=0.5)
    ground = np.column_stack([rng.uniform(-5, 35, 40_000), rng.uniform(-6, 10, 40_000), np.zeros(40_000)])
    scan = np.vstack([scan, ground]) + rng.normal(0, 0.01, (len(scan) + len(ground), 3)) + [0.3, 0.0, 0.0]
    found = local_search.search(design, scan, np.eye(4), BasinConfig(), keep_start=0.15)
    truth = from_rotation_translation(np.eye(3), [-0.3, 0.0, 0.0])  # scan -> design

    def judged(pose, second=None):  # the pose as the search's best and the fine step's: nothing else to disagree
        found_it = dataclasses.replace(found, best=pose, start=np.eye(4))
        return local_search.judge(found_it, pose, design.corners, BasinConfig(), GateConfig(), "d", second=second)

    return judged, truth


def test_of_two_fits_landing_apart_one_the_net_profile_pins_needs_a_smaller_lead(closed_corridor):
    """The sweep's 08-22 y +0.5 m: the fit from the search's start 0.3 cm from the truth, the one from the coarse
    pose 0.69 m along the bridge, explaining 1.012x less net: refused for want of 1.02x. Where every pose slid
    0.3-0.5 m along explains 1 % less, a lead of 1/0.99 tells; where it does not, it is still refused."""
    judged, truth = closed_corridor
    other = from_rotation_translation(np.eye(3), [0.6, 0.0, 0.0]) @ truth
    figures = judged(truth, second=(other, 1012, 1000))
    assert figures["gate_profile_drop"] >= GateConfig().min_profile_drop
    with pytest.raises(RegistrationError, match="needed to tell, or 1.010x where the net slid"):
        judged(truth, second=(other, 1008, 1000))


def test_a_pose_the_walls_leave_free_is_taken_where_the_end_of_the_corridor_puts_it(closed_corridor):
    """The closing wall is 2.5 % of the walls the scan explains, too few for the walls' share (6 %), but every
    pose slid 0.3-0.5 m along the corridor explains 3 % less net (the sweep's 08-22, an end panel's and the
    deck's ends against the parapets: the fine step 0.3 cm from the truth, refused). The pose is accepted 0.3 m
    from the coarse pose; one 0.3 m past it, which the end does not put there, is refused."""
    judged, truth = closed_corridor
    figures = judged(truth)
    assert figures["gate_wall_pin"] < GateConfig().min_pin and abs(figures["gate_unpinned_move_m"] - 0.3) < 0.01
    assert figures["gate_profile_drop"] >= GateConfig().min_profile_drop
    with pytest.raises(RegistrationError, match="walls do not pin the pose .* 0.60 m from where the coarse step"):
        judged(from_rotation_translation(np.eye(3), [-0.3, 0.0, 0.0]) @ truth)


def test_a_pose_moved_across_walls_that_pin_it_is_accepted(scene):
    design, scan = scene
    moved, truth = _drifted(scan, (0.3, 0.2, 0.0), 0.0)
    found = local_search.search(design, moved, np.eye(4), BasinConfig(), keep_start=0.15)
    figures = local_search.judge(found, found.best, design.corners, BasinConfig(), GateConfig(), "d")
    assert pose_gap(truth, found.best, design.corners)[0] < 0.02
    assert figures["gate_wall_pin"] >= GateConfig().min_pin


def test_the_ground_is_no_evidence_of_the_pose_but_a_slab_built_on_it_is():
    """Open ground (with stray returns 1 m under it) is ground; a 0.4 m slab's top on it is not, nor its sides."""
    rng = np.random.default_rng(3)
    n = 60_000
    ground = np.column_stack([rng.uniform(-20, 30, n), rng.uniform(-20, 26, n), np.zeros(n)])
    ground = ground[~((ground[:, 0] > 0) & (ground[:, 0] < 10) & (ground[:, 1] > 0) & (ground[:, 1] < 6))]
    top = np.column_stack([rng.uniform(0, 10, 6000), rng.uniform(0, 6, 6000), np.full(6000, 0.4)])
    side = np.column_stack([rng.uniform(0, 10, 1500), np.zeros(1500), rng.uniform(0, 0.4, 1500)])
    stray = np.column_stack([rng.uniform(-20, 30, 300), rng.uniform(-20, 26, 300), np.full(300, -1.0)])
    points = np.vstack([ground, top, side, stray]) + rng.normal(0, 0.01, (len(ground) + 7800, 3))
    normals, _ = estimate_normals(points)
    mask = local_search.ground(points, normals, BasinConfig())
    g, t = len(ground), len(top)
    assert mask[:g].mean() > 0.95
    assert mask[g : g + t].mean() < 0.02 and mask[g + t : g + t + 1500].mean() < 0.02


def test_a_drift_beyond_the_range_is_refused_even_when_the_coarse_pose_refined_explains_most(scene):
    """2.2 m off (1.5 m searched): the strongest correlation peak lies on the edge. Had the search's refinement
    preferred the coarse pose refined (no peak led elsewhere; the demo's 07-24 x +2 m), the gate still refuses."""
    design, scan = scene
    moved, _ = _drifted(scan, (2.2, 0.0, 0.0), 0.0)
    found = local_search.search(design, moved, np.eye(4), BasinConfig(), keep_start=0.15)
    assert found.peak_at_edge
    stayed = dataclasses.replace(found, best=np.eye(4), start=np.eye(4), at_edge=False, peak_led=False)
    with pytest.raises(RegistrationError, match="strongest correlation peak .* on the edge .* date not measured$"):
        local_search.judge(stayed, np.eye(4), design.corners, BasinConfig(), GateConfig(), "d")


def test_a_drift_within_the_range_leaves_the_strongest_peak_inside_it(scene):
    design, scan = scene
    for shift in ((0.0, 0.0, 0.0), (0.7, -0.6, 0.3)):
        found = local_search.search(design, _drifted(scan, shift, 0.0)[0], np.eye(4), BasinConfig(), keep_start=0.15)
        assert not found.peak_at_edge


def test_a_pose_lining_the_scan_up_with_unbuilt_elements_does_not_win_over_the_built_ones(tmp_path):
    """Development bridge 105, 2017-11-18 (girders of span 3 up, deck and approach slabs not started; one date at
    150 k points): the search's fit slides the design 27 cm down, the girders' tops onto the unbuilt deck's top
    and the fill onto the unbuilt approach slabs', and explains more of the scan over the whole design than the
    true pose; the fine step from there lands 28 cm off, from the coarse pose 0.3 cm. The two fits are told apart
    per element (``_Fit.net``): the date lands within 2 cm of the truth or is refused, never 28 cm off (it was)."""
    from progress_pipeline import stages
    from progress_pipeline.io.project import load_project
    from progress_pipeline.method import build_method
    from progress_pipeline.simulate.family import generate_family_project
    from progress_pipeline.tools.evaluation import true_transforms

    root = generate_family_project(tmp_path / "b105", 105, points_per_epoch=150_000, dates=[1])
    project = load_project(root)
    config = project.config
    assert [e.key for e in project.epochs] == ["2017-11-18"]
    virtual = stages.virtual_cloud(project.elements, config)
    coarse = stages.coarse_registration(
        config, project.control_points, project.epochs, project.scan_origin, virtual, root / "scans"
    )
    scan = stages.ingest(project.epochs[0], config, project.scan_origin, stages.scan_box(virtual, coarse))
    truth = true_transforms(project)["2017-11-18"]
    vertices = np.vstack([e.vertices for e in project.elements])
    try:
        registration = stages.register(build_method(config), virtual, scan, coarse)
    except RegistrationError as refused:
        assert "date not measured" in str(refused)
        return
    error, degrees = pose_gap(truth, registration.transform, vertices)
    assert error < 0.02 and degrees < 0.1
    assert registration.figures["gate_fine_vs_other_start_m"] > 0.2  # the two fits did land apart
    assert registration.figures["gate_fine_net"] > registration.figures["gate_other_start_net"]


def test_the_fit_from_the_coarse_pose_is_made_while_the_search_runs(monkeypatch):
    # It is needed whatever the search finds (the fit itself, or the second opinion), so it runs on the other
    # core beside the search; the search waits here until it has begun (sequentially it never would).
    started, calls = threading.Event(), []

    def fit(start, give_up):
        calls.append(give_up)
        started.set()
        return None  # slid beyond its reach: ``register`` fits again from the search's start without giving up

    def search(design, scan, start, cfg, keep_start, starts_off=()):
        assert started.wait(5), "the search ran before the fit from the coarse pose began"
        return types.SimpleNamespace(start=start)

    monkeypatch.setattr(local_search, "search", search)
    monkeypatch.setattr(local_search, "basin_design", lambda virtual, cfg: None)
    out = local_search.register(None, np.zeros((0, 3)), np.eye(4), BasinConfig(), GateConfig(), "d", fit, 0.15, True)
    assert out is None and calls == [True, False]
