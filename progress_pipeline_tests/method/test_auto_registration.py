"""Automatic coarse registration (coarse = "auto") on small simulated scenes: a known design -> scan transform
(any heading, a far-away origin) is recovered, a scene that does not pin the pose fails loudly, and each
quality figure can fail it."""

from __future__ import annotations

import numpy as np
import pytest

from progress_pipeline.config import AutoRegistrationConfig
from progress_pipeline.errors import RegistrationError
from progress_pipeline.io.project import load_project
from progress_pipeline.method.auto_registration import AutoRegistration, ScanDate, auto_register, check
from progress_pipeline.method.sampling import virtual_cloud, voxel_downsample
from progress_pipeline.method.transforms import apply, from_rotation_translation, pose_gap, rotation_z
from progress_pipeline.method.visibility import estimate_trajectory
from progress_pipeline.model import ElementMesh
from progress_pipeline.orchestration.runner import run_in_lake
from progress_pipeline.simulate import generate_demo_project
from progress_pipeline.simulate.bridge import get_layout
from progress_pipeline.simulate.lidar import ScannerConfig, lane_trajectory, simulate_pass
from progress_pipeline.simulate.scene import Crop, Scene, SceneMesh
from progress_pipeline.tools.evaluation import transform_gaps
from progress_pipeline_tests.builders import box_mesh

# Element boxes standing on the ground (z = 0), seen from a lane at y = -6 (scene categories must be
# simulator categories: the boxes borrow demo element names).
SLAB = ((0.0, 0.0, 0.0), (10.0, 6.0, 0.4))
WALL = ((14.0, 2.0, 0.0), (24.0, 2.4, 3.0))
BLOCK = ((30.0, 1.0, 0.0), (33.0, 3.0, 1.5))
NAMES = ("Deck", "Abutment_N", "Wingwall_SL")


# Scan frame = this transform of the design frame: an unrelated heading and an origin hundreds of metres off.
TRUE = from_rotation_translation(rotation_z(137.0), np.array([412.0, -265.0, 7.5]))


def scan_of(boxes, seed=3) -> list[ScanDate]:
    meshes = [SceneMesh(name, *box_mesh(*b)) for name, b in zip(NAMES, boxes)]
    ground = np.array([[-40, -30, 0], [80, -30, 0], [80, 40, 0], [-40, 40, 0]], float)
    meshes.append(SceneMesh("terrain", ground, np.array([[0, 1, 2], [0, 2, 3]])))
    scene = Scene(get_layout("truax"), None, tuple(meshes), Crop(xi=(-1e4, 1e4), y=(-1e4, 1e4)), water_z=-1e9)
    cfg = ScannerConfig(speed_mps=4.0, azimuth_steps=500)
    points = simulate_pass(
        scene, lane_trajectory(-10, 45, -6.0, 2.0, 4.0), cfg, np.random.default_rng(seed), max_points=400_000
    )[0]
    moved = apply(TRUE, points)
    return [
        ScanDate(moved[voxel_downsample(moved, AutoRegistrationConfig().refine_voxel)], estimate_trajectory(moved, 2.0))
    ]


def design_of(boxes):
    return virtual_cloud([ElementMesh(n, *map(np.asarray, box_mesh(*b))) for n, b in zip(NAMES, boxes)], 0.03)


def test_known_heading_and_offset_recovered_without_control_points():
    boxes = (SLAB, WALL, BLOCK)
    design = design_of(boxes)
    found = auto_register(design.points, design.normals, scan_of(boxes), "small scene")
    moved, degrees = pose_gap(TRUE, found.transform, design.points)
    assert moved < 0.02 and degrees < 0.1, (moved, degrees)
    assert found.support > 0.3  # half of the faces seen from the lane explained (0.50 measured); the rest is hidden


def test_structure_that_looks_the_same_turned_half_a_turn_fails_loudly():
    # One slab seen from one side: turned 180 degrees its far side lands on the seen near side.
    boxes = (((0.0, 0.0, 0.0), (10.0, 6.0, 0.4)),)
    design = design_of(boxes)
    with pytest.raises(RegistrationError, match="one slab: automatic coarse registration is (ambiguous|not pinned)"):
        auto_register(design.points, design.normals, scan_of(boxes), "one slab")


@pytest.mark.parametrize(
    "figures, message",
    [
        ({"support": 0.05}, "found no pose"),
        ({"runner_up": 0.97}, "ambiguous: a different pose"),
        ({"rmse_ratio": 1.5}, "ambiguous: the pose explaining the most fits it 1.50x as loosely"),
        ({"slid": 0.96}, "not pinned along the structure"),
    ],
)
def test_each_quality_figure_fails_the_registration_on_its_own(figures, message):
    good = dict(support=0.5, runner_up=0.8, rmse_ratio=1.0, slid=0.1)
    result = AutoRegistration(np.eye(4), **{**good, **figures}, rmse=0.02)
    with pytest.raises(RegistrationError, match=message):
        check(result, "scans/", AutoRegistrationConfig())
    check(AutoRegistration(np.eye(4), **good, rmse=0.02), "scans/", AutoRegistrationConfig())


@pytest.fixture(scope="module")
def late_demo(tmp_path_factory):
    """Two late demo dates (the bridge complete, two passes each, 0.5 M points), with control points."""
    return generate_demo_project(tmp_path_factory.mktemp("auto") / "demo", dates=["2018-09-04", "2018-10-22"])


def test_demo_scans_register_without_control_points_as_with_them(late_demo, tmp_path):
    with_points = load_project(late_demo)
    automatic = load_project(late_demo, coarse="auto")
    reference = run_in_lake(late_demo, tmp_path / "with-points", report=False)  # poses and POC: no report needed
    found = run_in_lake(late_demo, tmp_path / "auto", coarse="auto", report=False)
    gaps = transform_gaps(with_points, reference, automatic, found)
    assert len(gaps) == 2
    assert gaps["gap_m"].max() < 0.02 and gaps["gap_deg"].max() < 0.1, gaps
    np.testing.assert_allclose(found.poc["poc"].to_numpy(), reference.poc["poc"].to_numpy(), atol=1.0)
