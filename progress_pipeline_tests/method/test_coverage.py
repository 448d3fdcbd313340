"""The default (coverage) method on small simulated scenes with known answers: the report's failure cases.

Each scene is ray cast with the demo's mobile-lidar simulator (64 beams, 3.5 cm range noise) from a truck
driving past at y = -6 m; design and scan share a frame (coarse = none)."""

from __future__ import annotations

import numpy as np
import pytest

from progress_pipeline.config import ProjectConfig, RegistrationConfig
from progress_pipeline.method import coverage
from progress_pipeline.method.coarse import CoarseRegistration, identity
from progress_pipeline.method.neighbours import Tree
from progress_pipeline.method.sampling import virtual_cloud
from progress_pipeline.method.transforms import apply
from progress_pipeline.model import ElementMesh
from progress_pipeline.simulate.bridge import get_layout
from progress_pipeline.simulate.lidar import ScannerConfig, lane_trajectory, simulate_pass
from progress_pipeline.simulate.scene import Crop, Scene, SceneMesh
from progress_pipeline_tests.builders import box_mesh

SLAB = ((0.0, 0.0, 0.0), (10.0, 6.0, 0.4))  # on the ground
WALL = ((14.0, 2.0, 0.0), (24.0, 2.4, 3.0))  # a wall poured in lifts
BLOCK = ((30.0, 1.0, 0.0), (33.0, 3.0, 1.5))  # behind a tall truck
CONFIG = ProjectConfig(name="small", registration=RegistrationConfig(coarse="none"))
CFG = CONFIG.coverage


def mesh(category, lo, hi) -> SceneMesh:
    v, f = box_mesh(lo, hi)
    return SceneMesh(category, v, f)


def ground(z=0.0) -> SceneMesh:
    v = np.array([[-40, -30, z], [80, -30, z], [80, 40, z], [-40, 40, z]], float)
    return SceneMesh("terrain", v, np.array([[0, 1, 2], [0, 2, 3]]))


def skins(lo, hi, gap=0.03, thickness=0.02) -> list[SceneMesh]:
    """Form panels 3-5 cm outside the four side faces, rising 5 cm above the top (as the demo's)."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    g, t, top = gap, gap + thickness, z1 + 0.05
    return [
        mesh("formwork", (x0 - t, y0 - t, z0), (x1 + t, y0 - g, top)),
        mesh("formwork", (x0 - t, y1 + g, z0), (x1 + t, y1 + t, top)),
        mesh("formwork", (x0 - t, y0 - g, z0), (x0 - g, y1 + g, top)),
        mesh("formwork", (x1 + g, y0 - g, z0), (x1 + t, y1 + g, top)),
    ]


# Scene categories must be simulator categories: element meshes borrow demo element names.
SLAB_C, WALL_C, BLOCK_C = "Deck", "Abutment_N", "Wingwall_SL"


def scan(meshes: list[SceneMesh], seed=1) -> np.ndarray:
    scene = Scene(get_layout("truax"), None, tuple(meshes), Crop(xi=(-1e4, 1e4), y=(-1e4, 1e4)), water_z=-1e9)
    cfg = ScannerConfig(speed_mps=4.0, azimuth_steps=500)
    rng = np.random.default_rng(seed)
    return simulate_pass(scene, lane_trajectory(-10, 45, -6.0, 2.0, 4.0), cfg, rng, max_points=400_000)[0]


def measure(points: np.ndarray, elements: dict[str, tuple]) -> dict:
    design = [ElementMesh(n, *map(np.asarray, box_mesh(*b))) for n, b in elements.items()]
    virtual = virtual_cloud(design, CONFIG.sampling.spacing)
    method = coverage.CoverageMethod(CONFIG)
    registration = method.register(virtual, points, identity(), "small scene")
    segments = method.segment(virtual, registration, points)
    meshes = [(e.vertices, e.faces) for e in design]
    results = method.measure(virtual, registration, segments, points, meshes)
    return {r.element: r for r in results}


def test_l_shaped_partial_slab_gets_its_true_share():
    """Three quarters poured in an L: the plan convex hull of the report would read ~100 %."""
    built = [mesh(SLAB_C, (0, 0, 0), (10, 3, 0.4)), mesh(SLAB_C, (0, 3, 0), (5, 6, 0.4)), mesh(WALL_C, *WALL)]
    result = measure(scan([ground(), *built]), {"Slab": SLAB, "Wall": WALL})["Slab"]
    assert result.status == "in-progress" and abs(result.poc_raw - 75) <= 5, result


def test_half_height_wall_reads_half_from_its_sides():
    built = mesh(WALL_C, WALL[0], (24.0, 2.4, 1.5))
    result = measure(scan([ground(), mesh(SLAB_C, *SLAB), built]), {"Wall": WALL, "Slab": SLAB})["Wall"]
    assert abs(result.poc_raw - 50) <= 7, result


def test_complete_wall_and_slab_read_complete():
    results = measure(scan([ground(), mesh(SLAB_C, *SLAB), mesh(WALL_C, *WALL)]), {"Slab": SLAB, "Wall": WALL})
    assert results["Slab"].poc_raw >= 95 and results["Wall"].poc_raw >= 95, results


def test_fill_flush_with_a_slab_bottom_is_not_concrete():
    """The ground sits exactly at the unbuilt slab's bottom face (and fill rises against the wall's foot)."""
    fill_at_wall_foot = mesh("fill", (13.0, 1.0, 0.0), (25.0, 3.4, 0.6))
    results = measure(scan([ground(0.0), mesh(WALL_C, *WALL), fill_at_wall_foot]), {"Slab": SLAB, "Wall": WALL})
    assert not results["Slab"].detected and results["Slab"].status == "not-started", results["Slab"]
    assert results["Wall"].poc_raw >= 90, results["Wall"]  # the wall itself, above the fill, still reads built


def test_formwork_skins_are_not_concrete():
    """Forms around the wall, nothing of its concrete showing: not read as built, and not as 0 % either -
    in forms (a lift cast inside would scan the same)."""
    results = measure(scan([ground(), mesh(SLAB_C, *SLAB), *skins(*WALL)]), {"Wall": WALL, "Slab": SLAB})
    assert not results["Wall"].detected and results["Wall"].status == "in-forms", results["Wall"]
    assert results["Slab"].poc_raw >= 95


def test_an_unbuilt_wall_without_forms_reads_not_started():
    results = measure(scan([ground(), mesh(SLAB_C, *SLAB)]), {"Wall": WALL, "Slab": SLAB})
    assert not results["Wall"].detected and results["Wall"].status == "not-started", results["Wall"]


@pytest.mark.parametrize("built", [True, False], ids=["built", "not-built"])
def test_element_under_a_shelter_is_occluded_not_unbuilt(built):
    """A site container / tent stands over the element: no beam reaches its faces, built or not."""
    (x0, y0, _), (x1, y1, z1) = BLOCK
    shelter = [
        mesh("vehicle", (x0 - 0.6, y0 - 0.6, 0), (x1 + 0.6, y0 - 0.5, z1 + 0.6)),
        mesh("vehicle", (x0 - 0.6, y1 + 0.5, 0), (x1 + 0.6, y1 + 0.6, z1 + 0.6)),
        mesh("vehicle", (x0 - 0.6, y0 - 0.6, 0), (x0 - 0.5, y1 + 0.6, z1 + 0.6)),
        mesh("vehicle", (x1 + 0.5, y0 - 0.6, 0), (x1 + 0.6, y1 + 0.6, z1 + 0.6)),
        mesh("vehicle", (x0 - 0.6, y0 - 0.6, z1 + 0.5), (x1 + 0.6, y1 + 0.6, z1 + 0.6)),
    ]
    meshes = [ground(), mesh(SLAB_C, *SLAB), *shelter] + ([mesh(BLOCK_C, *BLOCK)] if built else [])
    results = measure(scan(meshes), {"Slab": SLAB, "Block": BLOCK})
    assert results["Block"].status == "occluded" and not results["Block"].detected, results["Block"]
    assert results["Slab"].poc_raw >= 95  # the rest of the scene is read as usual


def _cells(
    up: int, side: int, seen_up: int, seen_side: int, built_up: int = 0, built_side: int = 0, formed_side: int = 0
):
    """One element's cells (0.25 m): ``up`` on its top, ``side`` on its sides; of each, the first ``seen_*``
    observed, the first ``built_*`` of those covered, and on the sides the last ``formed_side`` of the seen
    ones a surface just off the face."""
    n = up + side
    cells = coverage.SurfaceCells(
        of_point=np.zeros(0, np.intp),
        centre=np.zeros((n, 3)),
        normal=np.zeros((n, 3)),
        area=np.full(n, 0.0625),
        element=np.zeros(n, np.int32),
        face=np.r_[np.full(up, coverage.UP), np.full(side, coverage.SIDE)],
        patch=np.arange(n),
        bearing=np.full(n, -1),
    )
    i_up, i_side = np.arange(up), np.arange(side)
    observed = np.r_[i_up < seen_up, i_side < seen_side]
    covered = np.r_[i_up < built_up, i_side < built_side]
    off_face = np.r_[np.zeros(up, bool), (i_side >= seen_side - formed_side) & (i_side < seen_side)]
    evidence = coverage.CellEvidence(covered=covered, observed=observed, off_face=off_face, formed=np.zeros(n, bool))
    return cells, evidence


def _wall_cells(seen_up: int, seen_side: int):
    """A wall: 36 cells on its top, 680 on its sides, none built."""
    return _cells(36, 680, seen_up, seen_side)


def test_nothing_built_needs_a_real_share_of_the_element_seen():
    """A strip of a buried wall's top seen empty (a third of the top, 1.7 % of the wall's faces; the demo's
    spoil-covered wingwall showed 3 % with 1 cm noise) is no evidence the wall is not built; a third of its sides
    seen empty is."""
    strip = coverage.element_poc(*_wall_cells(seen_up=12, seen_side=0), 0, "Wall", CFG)
    assert strip.status == "occluded" and strip.poc_raw is None, strip
    sides = coverage.element_poc(*_wall_cells(seen_up=12, seen_side=230), 0, "Wall", CFG)
    assert sides.status == "not-started" and not sides.detected, sides


def test_noisy_slab_edges_do_not_overrule_its_top():
    """A slab whose top is well seen and 37 % built; its thin edges, noisy, show a few "off-face" patches that
    look like forms (what 6 cm range noise did to the demo's end panels): the top decides, not the edges.
    A parapet with forms along the rest of it, whose sides are most of what is seen, still takes the lesser."""
    slab = coverage.element_poc(
        *_cells(1264, 192, seen_up=1258, seen_side=72, built_up=472, built_side=6, formed_side=26), 0, "Slab", CFG
    )
    assert abs(slab.poc_raw - 37) <= 1, slab
    parapet = coverage.element_poc(
        *_cells(160, 1056, seen_up=150, seen_side=700, built_up=150, built_side=420, formed_side=200), 0, "Parapet", CFG
    )
    assert parapet.poc_raw == 60, parapet


def test_a_slab_top_seen_well_and_empty_is_not_started_whatever_its_edges_show():
    """An approach slab not yet cast, its top (610 cells) seen and empty; its edges lie on the wingwalls' and the
    backwall's faces, which are built, so 39 % of its seen edges look covered (dev bridge 104, 2019-12-08: read 39
    from the edges). The top decides: not started. A wall poured part way, its top empty and its sides most of
    what is seen, still reads from its sides."""
    slab = coverage.element_poc(*_cells(746, 200, seen_up=642, seen_side=80, built_side=31), 0, "ApproachSlab", CFG)
    assert slab.status == "not-started" and not slab.detected, slab
    wall = coverage.element_poc(*_cells(36, 680, seen_up=30, seen_side=600, built_side=300), 0, "Wall", CFG)
    assert wall.poc_raw == 50, wall


# ------------------------------------------------------------------ the fine step against forms


def test_wall_shift_reads_the_shift_whatever_stands_proud_of_both_faces():
    """Four walls (normals at 0, 30, 90, 120 degrees), two of them in forms 4 cm proud of both faces; the
    scan sits 3 cm east and 2 cm north of the design: half the difference of each wall's two faces tells it."""
    shift = np.array([0.03, 0.02, 0.0])
    angles = np.radians([0, 30, 90, 120])
    proud = np.array([0.0, 0.04, 0.0, 0.04])
    normal = np.vstack(
        [np.c_[np.cos(angles), np.sin(angles), np.zeros(4)], -np.c_[np.cos(angles), np.sin(angles), np.zeros(4)]]
    )
    mean = np.r_[proud, proud] + normal @ shift
    opposite = np.r_[np.arange(4, 8), np.arange(4)]
    count = np.full(8, 50)
    np.testing.assert_allclose(coverage.wall_shift(mean, count, opposite, normal, CFG), shift, atol=1e-9)
    count[[0, 4]] = 3  # a wall with too little support on one face is not read: the other three still pin it
    np.testing.assert_allclose(coverage.wall_shift(mean, count, opposite, normal, CFG), shift, atol=1e-9)


def _walls_reading(pairs: int, shift: np.ndarray, scatter: float, seed: int = 3):
    """Patch offsets of ``pairs`` walls (normals along x and y), forms 4 cm proud of both faces, the scan sitting
    ``shift`` off, each face's mean offset scattered by ``scatter``; and a ``patch_offsets`` of a pose."""
    rng = np.random.default_rng(seed)
    angles = rng.choice([0.0, np.pi / 2], pairs)
    n = np.c_[np.cos(angles), np.sin(angles), np.zeros(pairs)]
    normal = np.vstack([n, -n])
    opposite = np.r_[np.arange(pairs, 2 * pairs), np.arange(pairs)]
    proud = 0.04 + rng.normal(0, scatter, 2 * pairs)

    def patch_offsets(to_design):
        return proud + normal @ (shift + to_design[:3, 3]), np.full(2 * pairs, 40)

    return patch_offsets, opposite, normal


def test_a_fit_many_two_faced_walls_place_off_is_moved_where_they_say():
    """Demo 07-13's case: 100 walls in forms on both faces all read the fit 4.5 cm off along x; nothing else
    pins x, so the fit slid onto one face of each. It is moved there (no refit), within a millimetre."""
    shift = np.array([0.045, 0.0, 0.0])
    patch_offsets, opposite, normal = _walls_reading(100, shift, scatter=0.002)
    settled = coverage.settle_by_walls(np.eye(4), patch_offsets, opposite, normal, CFG)
    np.testing.assert_allclose(settled[:3, 3], -shift, atol=1e-3)


@pytest.mark.parametrize(("pairs", "scatter"), [(20, 0.002), (100, 0.03)], ids=["few-walls", "walls-disagree"])
def test_a_fit_few_or_disagreeing_walls_place_off_is_left_alone(pairs, scatter):
    """Demo 08-14's case: 11 pairs (a slab's top against its falsework-hidden bottom) read a good fit 11 cm off;
    and walls whose faces scatter by 3 cm: not evidence enough to move a fit."""
    patch_offsets, opposite, normal = _walls_reading(pairs, np.array([0.045, 0.0, 0.0]), scatter)
    settled = coverage.settle_by_walls(np.eye(4), patch_offsets, opposite, normal, CFG)
    np.testing.assert_array_equal(settled, np.eye(4))


def test_opposite_patches_pair_the_two_faces_of_a_wall_or_plate_only():
    wall, slab = ((0.0, 0.0, 0.0), (6.0, 0.4, 3.0)), ((10.0, 0.0, 0.0), (16.0, 6.0, 0.4))
    design = [ElementMesh(n, *map(np.asarray, box_mesh(*b))) for n, b in {"Wall": wall, "Slab": slab}.items()]
    virtual = virtual_cloud(design, CONFIG.sampling.spacing)
    patch_of = np.unique(coverage._cell_keys(virtual, CFG.patch), return_inverse=True)[1].ravel()
    opposite, normal = coverage.opposite_patches(virtual.points, virtual.normals, virtual.labels, patch_of, CFG)
    labels = virtual.labels[np.unique(patch_of, return_index=True)[1]]
    # patches of a face (the method pairs those with trim_pair_points of support; a corner's single sample,
    # kept with the normal of whichever face sampled it first, is no face)
    support = np.bincount(patch_of)
    long_faces = (labels == 0) & (np.abs(normal[:, 1]) > 0.99) & (support >= CFG.trim_pair_points)
    assert np.all(opposite[long_faces] >= 0)
    assert np.all(np.einsum("ij,ij->i", normal[opposite[long_faces]], normal[long_faces]) < -0.99)  # the face behind
    slab_sides = (labels == 1) & (np.abs(normal[:, 2]) < 0.5)
    assert np.all(opposite[slab_sides] == -1)  # 6 m apart: not a wall's two faces
    slab_paired = (labels == 1) & (opposite >= 0)
    assert slab_paired.any() and np.all(np.abs(normal[slab_paired, 2]) > 0.99)  # top and bottom, 0.4 m apart


def _error_along(registration, vertices) -> float:
    return float(np.linalg.norm(apply(registration.transform, vertices) - vertices, axis=1).max())


def test_forms_on_both_faces_of_a_wall_do_not_pull_the_fine_step():
    """A built wall and a wall standing in forms 3-5 cm proud, scanned from both sides; the start is 4 cm off
    across the walls. Judged at that start the built wall's faces sit 4 cm off (trimmed as not concrete) and
    one side's forms on the face: the plain trimmed fit slid onto the forms. The walls' two faces tell the
    shift whatever stands proud of them."""
    built, formed = ((14.0, 2.0, 0.0), (24.0, 2.4, 3.0)), ((28.0, 2.0, 0.0), (38.0, 2.4, 3.0))
    meshes = [ground(), mesh(SLAB_C, *SLAB), mesh(WALL_C, *built), *skins(*formed)]
    scene = Scene(get_layout("truax"), None, tuple(meshes), Crop(xi=(-1e4, 1e4), y=(-1e4, 1e4)), water_z=-1e9)
    cfg = ScannerConfig(speed_mps=4.0, azimuth_steps=500)
    rng = np.random.default_rng(7)
    points = np.vstack(
        [
            simulate_pass(scene, lane_trajectory(-10, 50, y, 2.0, 4.0), cfg, rng, max_points=300_000)[0]
            for y in (-6.0, 10.0)
        ]
    )
    design = [
        ElementMesh(n, *map(np.asarray, box_mesh(*b)))
        for n, b in {"Slab": SLAB, "Built": built, "Formed": formed}.items()
    ]
    virtual = virtual_cloud(design, CONFIG.sampling.spacing)
    start = np.eye(4)
    start[1, 3] = 0.04
    registration = coverage.CoverageMethod(CONFIG).register(
        virtual, points, CoarseRegistration(start, np.zeros(0)), "small scene"
    )
    vertices = np.vstack([e.vertices for e in design])
    assert _error_along(registration, vertices) < 0.01, registration.transform


def test_segment_and_measure_ask_the_design_tree_once_and_get_what_a_fresh_query_gives(monkeypatch):
    """The nearest design points of a date's scan (segment) and of its segments (measure, from the stored
    segments) are answered once per cloud, and every kept answer is the one a fresh KD-tree query gives."""
    design = [ElementMesh(n, *map(np.asarray, box_mesh(*b))) for n, b in {SLAB_C: SLAB, WALL_C: WALL}.items()]
    virtual = virtual_cloud(design, CONFIG.sampling.spacing)
    points = scan([mesh(SLAB_C, *SLAB), mesh(WALL_C, *WALL), ground()])
    method = coverage.CoverageMethod(CONFIG)
    registration = method.register(virtual, points, identity(), "small scene")
    tree = coverage.design_tree(virtual)
    queried = []
    original = tree.query_in_order

    def counting(query, order, k=1, distance_upper_bound=None):
        queried.append(len(query))
        return original(query, order, k, distance_upper_bound)

    monkeypatch.setattr(tree, "query_in_order", counting)
    segments = method.segment(virtual, registration, points)
    stored = type(segments)(segments.points.copy(), segments.labels.copy(), segments.names)  # as read back
    method.measure(virtual, registration, stored, points, [(e.vertices, e.faces) for e in design])
    assert queried == [len(points)]  # the scan once; the segments' points not again
    to_design = np.linalg.inv(registration.transform)
    match = CONFIG.thresholds.match
    for asked in (apply(to_design, points), apply(to_design, stored.points)):
        kept = coverage.design_nearest(virtual, asked, match)
        fresh = Tree(virtual.points).query(asked, k=1, distance_upper_bound=match)
        assert np.array_equal(kept[0], fresh[0]) and np.array_equal(kept[1], fresh[1])
    moved = apply(to_design, points) + [0.01, 0, 0]  # another question: not answered from the kept ones
    fresh = Tree(virtual.points).query(moved, k=1, distance_upper_bound=match)
    assert np.array_equal(coverage.design_nearest(virtual, moved, match)[1], fresh[1])
    assert len(queried) == 2


def test_the_labelled_cloud_and_segment_sort_the_scan_once(monkeypatch):
    """Both visit the date's scan (design frame) in Morton order: the order is kept with the cloud beside the
    nearest answers, so the labelled cloud's query sorts it and segment reuses it (0.45 s at 3 M points); the
    segments are those of a process that sorted it again."""
    from progress_pipeline.method import neighbours
    from progress_pipeline.report.labels import label_asbuilt

    design = [ElementMesh(n, *map(np.asarray, box_mesh(*b))) for n, b in {SLAB_C: SLAB, WALL_C: WALL}.items()]
    points = scan([mesh(SLAB_C, *SLAB), mesh(WALL_C, *WALL), ground()])
    method = coverage.CoverageMethod(CONFIG)
    registration = method.register(virtual_cloud(design, CONFIG.sampling.spacing), points, identity(), "small scene")
    alone = method.segment(virtual_cloud(design, CONFIG.sampling.spacing), registration, points)
    virtual = virtual_cloud(design, CONFIG.sampling.spacing)
    sorted_rows, original = [], coverage.morton_order

    def counting(query, *args, **kwargs):
        sorted_rows.append(len(query))
        return original(query, *args, **kwargs)

    monkeypatch.setattr(coverage, "morton_order", counting)
    monkeypatch.setattr(neighbours, "morton_order", counting)  # where ``Tree.query`` sorts its queries
    label_asbuilt(points, virtual, registration.transform, CONFIG.thresholds.match)
    segments = method.segment(virtual, registration, points)
    assert sorted_rows.count(len(points)) == 1
    assert np.array_equal(segments.points, alone.points) and np.array_equal(segments.labels, alone.labels)


# A phase of the scan's thinning grid (in the frame, as since issue 19) at which the demo's 08-22 fit collapses
# unless the fit from the start as given is tried too: without ``fit_min_share`` the fit lands 0.21 m from the
# search's pose and the date is refused; with it, 2.2 mm from the truth (the only one of 12 random phases, seed
# 1, that does; with the grid at the crop's corner phases 3 and 7 of 8 collapsed, accepted 0.2 / 0.5 m off).
COLLAPSING_PHASES = {
    "phase-4": (0.002755911324306837, 0.07535131086748066, 0.053814331321927825),
}


@pytest.fixture(scope="module")
def demo_0822(tmp_path_factory):
    from progress_pipeline import stages
    from progress_pipeline.io.project import load_project
    from progress_pipeline.simulate.demo import generate_demo_project
    from progress_pipeline.tools.evaluation import true_transforms

    folder = generate_demo_project(tmp_path_factory.mktemp("demo0822") / "p", preset="test", dates=["2018-08-22"])
    project = load_project(folder)
    virtual = stages.virtual_cloud(project.elements, project.config)
    coarse = stages.coarse_registration(
        project.config, project.control_points, project.epochs, project.scan_origin, virtual, folder / "scans"
    )
    scan = stages.ingest(project.epochs[0], project.config, project.scan_origin, stages.scan_box(virtual, coarse))
    vertices = np.vstack([e.vertices for e in project.elements])
    default = stages.register(coverage.CoverageMethod(project.config), virtual, scan, coarse)
    return project, virtual, coarse, scan, true_transforms(project)["2018-08-22"], vertices, default


@pytest.mark.parametrize("phase", list(COLLAPSING_PHASES.values()), ids=list(COLLAPSING_PHASES))
def test_a_fit_that_collapses_onto_a_few_patches_gives_way_to_the_fit_from_the_start(demo_0822, phase):
    from progress_pipeline import stages
    from progress_pipeline.method.transforms import pose_gap

    project, virtual, coarse, scan, truth, vertices, default = demo_0822
    config = project.config.model_copy(
        update={"coverage": project.config.coverage.model_copy(update={"registration_grid_phase": phase})}
    )
    registration = stages.register(coverage.CoverageMethod(config), virtual, scan, coarse)
    error, _ = pose_gap(truth, registration.transform, vertices)
    assert error < 0.02, f"{error * 1000:.0f} mm from the truth"
    # paired about as much of the scan as the fit at the default phase (40,917 pairs), not 2.3 % of it
    assert registration.points_matched > 0.75 * default.points_matched, (registration.points_matched, default)
