"""Steps 5-6: top slices, clustering, convex hulls and equation 4-1 with known areas."""

import numpy as np
import trimesh

from progress_pipeline.method.completion import (
    largest_cluster,
    percentage_of_completion,
    plan_clusters,
    plan_hull_area,
    top_face_area,
    top_slice,
)
from progress_pipeline.method.denoise import statistical_outlier_removal
from progress_pipeline.method.matching import NeighbourIndex
from progress_pipeline.method.sampling import sample_triangles, virtual_cloud, voxel_downsample
from progress_pipeline.method.segmentation import element_fragment
from progress_pipeline.model import ElementMesh


def box(bounds, name="slab"):
    m = trimesh.creation.box(bounds=np.array(bounds, float))
    return ElementMesh(name, np.asarray(m.vertices, float), np.asarray(m.faces, np.int64))


def test_sampling_covers_a_coarse_box_surface_densely_with_exact_outline():
    slab = box(((0, 0, 0), (10, 4, 0.5)))
    assert len(slab.faces) == 12  # a real export: 12 triangles
    cloud = virtual_cloud([slab], 0.03)
    top = cloud.points[cloud.points[:, 2] > 0.49]
    assert len(top) > 10 * 4 / 0.03**2 * 0.9
    assert abs(plan_hull_area(top) - 40.0) < 1e-9
    assert np.allclose(cloud.normals[cloud.points[:, 2] > 0.499].mean(axis=0), [0, 0, 1], atol=0.05)


def test_sampling_long_sliver_triangle_costs_points_by_area_not_edge_length():
    v = np.array([[0, 0, 0], [30, 0, 0], [15, 0.01, 0.0]])
    points, _ = sample_triangles(v, np.array([[0, 1, 2]]), 0.03)
    assert len(points) < 5000  # edges ~2000 points; a lattice on the long edges would be ~500 000


def test_a_mesh_stored_in_float32_samples_to_the_cloud_of_the_same_mesh_in_float64():
    """An STL stores vertices in float32, an IFC in float64: the same design from both must give one virtual
    cloud. Dimensions that are whole multiples of the spacing (4.2 m at 3 cm) put a plain ceil and the sample
    lattice on the last bits of the vertices (demo: ~2,100 points of 2.3 M other)."""
    exact = box(((96.3, 51.9, 4.0), (112.5, 56.1, 4.6)))
    rounded = ElementMesh("slab", exact.vertices.astype(np.float32).astype(np.float64), exact.faces)
    assert np.abs(rounded.vertices - exact.vertices).max() > 1e-7  # float32 does move these vertices
    a, b = (virtual_cloud([m], 0.03).points for m in (exact, rounded))
    assert len(a) == len(b)
    assert np.abs(a - b).max() < 1e-5


def test_thinning_in_the_frame_keeps_its_points_when_the_crop_grows_at_an_edge():
    """A date's crop depends on the coarse pose (control points against a map conversion): a crop a few mm
    wider must thin to the same points away from its edge, as a grid from the crop's corner does not."""
    rng = np.random.default_rng(4)
    scan = np.round(rng.uniform([-5, -5, -0.5], [5, 5, 0.5], (200_000, 3)), 3)  # LAS coordinates: whole mm
    narrow = scan[scan[:, 1] > -4.995]
    in_frame = [set(map(tuple, c[voxel_downsample(c, 0.1, 0.00037, in_frame=True)])) for c in (scan, narrow)]
    at_corner = [set(map(tuple, c[voxel_downsample(c, 0.1)])) for c in (scan, narrow)]

    def away(kept):  # the points more than 0.2 m from the edge the crops differ at
        return {p for p in kept if p[1] > -4.8}

    assert away(in_frame[0]) == away(in_frame[1])
    moved = away(at_corner[0]) ^ away(at_corner[1])
    assert len(moved) > 0.05 * len(away(at_corner[0]))  # why it matters: a grid at the corner moves


def test_top_slice_keeps_points_within_thickness_of_highest():
    p = np.array([[0, 0, 1.0], [0, 0, 0.95], [0, 0, 0.9]])
    assert len(top_slice(p, 0.07)) == 2


def test_clusters_split_at_cluster_distance():
    a = np.column_stack([np.linspace(0, 5, 200), np.zeros(200)])
    b = a + [6.6, 0]  # 1.6 m gap
    c = a + [12.0, 0]  # 0.4 m gap from b... wait: b ends at 11.6 -> c starts at 12.0
    labels = plan_clusters(np.vstack([a, b, c]), 1.5)
    assert len(set(labels[:200])) == 1
    assert labels[0] != labels[200]
    assert labels[200] == labels[400]


def test_largest_cluster_drops_a_far_small_group():
    rng = np.random.default_rng(0)
    main = np.column_stack([rng.uniform(0, 10, 3000), rng.uniform(0, 4, 3000), np.zeros(3000)])
    far = np.column_stack([rng.uniform(20, 21, 50), rng.uniform(0, 1, 50), np.zeros(50)])
    kept = largest_cluster(np.vstack([main, far]), 1.5)
    assert len(kept) == 3000


def test_half_covered_slab_gives_poc_50():
    """A slab whose scan covers half its top face gives POC 50 +- 3 (equation 4-1)."""
    slab = box(((0, 0, 0), (12, 5, 0.4)))
    design = virtual_cloud([slab], 0.03).points
    rng = np.random.default_rng(3)
    # "Subsampled virtual cloud": the design points a noisy scan of the half-built slab (x < 6) supports.
    built = design[design[:, 0] <= 6.0]
    noisy_scan = built + rng.normal(0, 0.03, built.shape)
    supported = NeighbourIndex(noisy_scan).nearest_within(design, 0.07).query_index
    fragment = element_fragment(design, NeighbourIndex(design[supported]), 0.07, 0.07)
    poc = percentage_of_completion(top_face_area(fragment, 0.07, 1.5), top_face_area(design, 0.07, 1.5))
    assert abs(poc - 50) <= 3, poc


def test_equation_4_1_caps_and_rounds_like_the_appendix():
    assert percentage_of_completion(10.0, 8.0) == 100
    assert percentage_of_completion(3.45, 10.0) == 35  # MATLAB round: half away from zero
    assert percentage_of_completion(1.0, 0.0) == 0


def test_denoise_removes_isolated_points():
    rng = np.random.default_rng(4)
    grid = np.stack(np.meshgrid(np.arange(0, 3, 0.03), np.arange(0, 3, 0.03)), -1).reshape(-1, 2)
    cloud = np.column_stack([grid, np.zeros(len(grid))])
    outliers = rng.uniform(0, 3, (10, 3)) + [0, 0, 1.0]
    kept = statistical_outlier_removal(np.vstack([cloud, outliers]))
    assert not np.any(kept[:, 2] > 0.5)
