"""Steps 2-4: Horn's absolute orientation, nearest-neighbour matching and point-to-point ICP, on known answers."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from progress_pipeline.errors import RegistrationError
from progress_pipeline.method.coarse import absolute_orientation
from progress_pipeline.method.icp import point_to_point_icp
from progress_pipeline.method.matching import match_within
from progress_pipeline.method.registration import register_point_to_point
from progress_pipeline.method.sampling import sample_triangles
from progress_pipeline.method.transforms import apply, from_rotation_translation, rotation_angle_deg


def random_rigid(rng, max_angle_deg=180.0, max_shift=1000.0):
    rotation = Rotation.from_rotvec(rng.normal(size=3) / 2 * np.radians(max_angle_deg) / np.pi).as_matrix()
    return from_rotation_translation(rotation, rng.uniform(-max_shift, max_shift, 3))


def small_structure():
    """Deck on two abutments with a wall: faces in all three orientations, like a small bridge."""
    boxes = [
        ((0, 0, 4), (20, 8, 4.5)),
        ((-1, 0, 0), (0.5, 8, 4)),
        ((19.5, 0, 0), (21, 8, 4)),
        ((0, 8, 4.5), (20, 8.3, 5.4)),
    ]
    meshes = [trimesh.creation.box(bounds=np.array(b, float)) for b in boxes]
    return trimesh.util.concatenate(meshes)


def test_horn_recovers_random_rigid_transform_to_1e9():
    rng = np.random.default_rng(1)
    for _ in range(20):
        truth = random_rigid(rng)
        design = rng.uniform(-50, 50, (5, 3))
        result = absolute_orientation(design, apply(truth, design))
        assert np.abs(result.transform - truth).max() < 1e-9
        assert result.residuals.max() < 1e-9


def test_horn_reports_per_pair_residuals():
    rng = np.random.default_rng(2)
    design = rng.uniform(-20, 20, (6, 3))
    scan = design.copy()
    scan[3] += [0.0, 0.0, 0.5]  # one badly picked pair
    residuals = absolute_orientation(design, scan).residuals
    assert residuals.argmax() == 3 and residuals.shape == (6,)


def test_horn_rejects_too_few_and_collinear_pairs():
    with pytest.raises(RegistrationError, match="at least 3"):
        absolute_orientation(np.zeros((2, 3)), np.zeros((2, 3)))
    line = np.outer(np.arange(4.0), [1.0, 2.0, 0.5])
    with pytest.raises(RegistrationError, match="collinear"):
        absolute_orientation(line, line + 1)


def test_matching_keeps_only_pairs_within_threshold():
    target = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    query = np.array([[0.05, 0, 0], [0.5, 0, 0], [1.0, 0.069, 0]])
    m = match_within(query, target, 0.07)
    assert m.query_index.tolist() == [0, 2] and m.target_index.tolist() == [0, 1]


def test_icp_recovers_known_offset_between_independently_sampled_clouds():
    mesh = small_structure()
    design, _ = sample_triangles(mesh.vertices, mesh.faces, 0.08)
    # The "scan": an independent random sampling of the same surfaces, moved by a few cm and a fraction of a degree.
    scan_points, _ = trimesh.sample.sample_surface(mesh, 60_000, seed=7)
    truth = from_rotation_translation(
        Rotation.from_euler("zyx", [0.3, 0.1, -0.1], degrees=True).as_matrix(), [0.04, -0.03, 0.02]
    )
    scan = apply(truth, np.asarray(scan_points))
    result = point_to_point_icp(design, scan, 1e-6, 300)
    assert result.converged
    error = np.linalg.norm(apply(result.transform, design) - apply(truth, design), axis=1)
    assert error.max() < 0.005, error.max()  # the offset moved design points by up to 10 cm
    assert rotation_angle_deg(np.linalg.inv(truth) @ result.transform) < 0.02


def test_report_registration_builds_equal_size_subsampled_clouds_and_composes_coarse_then_fine():
    mesh = small_structure()
    design, _ = sample_triangles(mesh.vertices, mesh.faces, 0.1)
    scan_points, _ = trimesh.sample.sample_surface(mesh, 150_000, seed=3)
    georef = from_rotation_translation(Rotation.from_euler("z", 30, degrees=True).as_matrix(), [5000.0, 200.0, 10.0])
    scan = apply(georef, np.asarray(scan_points))
    coarse = absolute_orientation(design[:: len(design) // 5][:5], apply(georef, design[:: len(design) // 5][:5]))
    reg = register_point_to_point(design, scan, coarse, 0.07, 1e-6, 100)
    assert reg.points_matched == len(reg.matched_virtual) > 0.9 * len(design)
    assert np.allclose(reg.transform, reg.fine @ reg.coarse)
    assert np.abs(apply(reg.transform, design) - apply(georef, design)).max() < 0.01
    assert reg.rmse < 0.05  # nearest-neighbour spacing of a 150 k-point sampling, no noise


def test_plane_residual_of_an_unfitted_pose_is_the_planes_offset():
    """A floor sampled on a grid, the scan 2 cm above it and then lifted 3 cm more: the residual at the
    lifted pose is 5 cm over every pair within reach, and no pair at all when the reach is shorter."""
    from progress_pipeline.method.neighbours import Tree
    from progress_pipeline.method.point_to_plane import plane_residual

    g = np.stack(np.meshgrid(np.arange(0, 4, 0.05), np.arange(0, 4, 0.05)), -1).reshape(-1, 2)
    floor = np.column_stack([g, np.zeros(len(g))])
    up = np.tile([0.0, 0.0, 1.0], (len(floor), 1))
    scan = floor + [0.025, 0.025, 0.02]
    lifted = from_rotation_translation(np.eye(3), np.array([0.0, 0.0, 0.03]))
    rmse, pairs = plane_residual(scan, up, Tree(floor), floor, up, lifted, distance=0.1)
    assert rmse == pytest.approx(0.05, abs=1e-9) and pairs == len(scan)
    assert plane_residual(scan, up, Tree(floor), floor, up, lifted, distance=0.04) == (float("inf"), 0)
