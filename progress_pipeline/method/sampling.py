"""Step 1: the virtual point cloud — design surfaces sampled densely, each point labelled with its element.

The report used the vertices of a mesh re-tessellated to ~2.9 M triangles. Real exports are coarse (a box is
12 triangles), so we sample every triangle's *surface* on a regular grid of the given spacing, plus its
edges, which keeps hull outlines exact.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd

from ..model import ElementMesh, VirtualCloud
from .arrays import column_max, column_min


def sample_triangles(vertices: np.ndarray, faces: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points on the triangles at ``spacing`` (grid inside each triangle plus its edges), with face normals.

    Returns (points (N, 3), normals (N, 3)); duplicates along shared edges are removed.
    """
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]  # (F, 3, 3)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    double_area = np.linalg.norm(cross, axis=1)
    keep = double_area > 1e-12
    tri, cross, double_area = tri[keep], cross[keep], double_area[keep]
    normals = cross / double_area[:, None]

    # Reorder each triangle so that v0 -> v1 is its longest edge; then v2 projects inside [v0, v1].
    edge_len = np.stack([np.linalg.norm(tri[:, (k + 1) % 3] - tri[:, k], axis=1) for k in range(3)], axis=1)
    first = np.argmax(edge_len, axis=1)
    order = (first[:, None] + np.arange(3)[None, :]) % 3
    tri = np.take_along_axis(tri, order[:, :, None], axis=1)
    v0, v1, v2 = tri[:, 0], tri[:, 1], tri[:, 2]
    length = np.linalg.norm(v1 - v0, axis=1)
    u = (v1 - v0) / length[:, None]
    w = v2 - v0
    a = np.einsum("ij,ij->i", w, u)  # foot of the apex along the long edge, in [0, length]
    h_vec = w - a[:, None] * u
    height = np.linalg.norm(h_vec, axis=1)
    v = h_vec / height[:, None]

    # Interior grid in each triangle's own (u, v) frame: nu x nv candidates, keep those inside.
    nu = _steps(length, spacing)
    nv = _steps(height, spacing)
    counts = (nu + 1) * (nv + 1)
    tri_idx = np.repeat(np.arange(len(tri)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    i = local % (nu[tri_idx] + 1)
    j = local // (nu[tri_idx] + 1)
    x = i * (length / nu)[tri_idx]
    y = j * (height / nv)[tri_idx]
    t = y / height[tri_idx]
    # Strictly inside by 0.1 mm: the edges are sampled below, and a grid point on one would be in or out with the
    # last bits of the vertices (the same mesh stored in float32, as STL, and in float64, as IFC).
    tol = 1e-4
    inside = (x >= a[tri_idx] * t + tol) & (x <= length[tri_idx] - (length[tri_idx] - a[tri_idx]) * t - tol)
    tri_idx, x, y = tri_idx[inside], x[inside], y[inside]
    interior = v0[tri_idx] + x[:, None] * u[tri_idx] + y[:, None] * v[tri_idx]
    interior_normals = normals[tri_idx]

    # Edges at the same spacing, so outlines (and hence hull areas) are sampled exactly.
    edge_pts, edge_normals = [], []
    for start, end in ((v0, v1), (v1, v2), (v2, v0)):
        seg = np.linalg.norm(end - start, axis=1)
        n = _steps(seg, spacing)
        e_idx = np.repeat(np.arange(len(tri)), n + 1)
        k = np.arange((n + 1).sum()) - np.repeat(np.cumsum(n + 1) - (n + 1), n + 1)
        frac = (k / n[e_idx])[:, None]
        edge_pts.append(start[e_idx] + frac * (end - start)[e_idx])
        edge_normals.append(normals[e_idx])

    points = np.concatenate([interior, *edge_pts])
    point_normals = np.concatenate([interior_normals, *edge_normals])
    return deduplicate(points, point_normals, spacing / 4.0)


def _steps(length: np.ndarray, spacing: float) -> np.ndarray:
    """Intervals of at most ``spacing`` along ``length``. Design dimensions are often whole multiples of the
    spacing, where a plain ceil turns on the last bits: the same edge from a mesh stored in float32 (STL) and in
    float64 (IFC) would get a step more or fewer, and every sample of its triangle would move. Within a thousandth
    of a step of a multiple, the multiple is taken (float32 at 100 m from the origin is 8 um off)."""
    return np.maximum(np.ceil(length / spacing - 1e-3).astype(np.int64), 1)


def voxel_downsample(points: np.ndarray, voxel: float, phase=0.0, in_frame: bool = False) -> np.ndarray:
    """Indices of one point per occupied voxel (the first), deterministic, in increasing order. The grid starts
    ``phase`` (m, per axis) before the cloud's corner, or with ``in_frame`` its boundaries sit ``phase`` past
    the frame's multiples of ``voxel``: then two crops of one scan that differ at an edge (another coarse pose,
    another design file) thin to the same points away from it, where a grid at the corner moves every voxel
    (demo 06-22: a crop 2 mm wider in y, 1,586 of 106k thinned points other, the fine pose 1.9 mm other).

    First occurrences come from a hash table (pandas), 4-5x faster than numpy's sort-based unique; the same
    indices."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.intp)
    phase = np.asarray(phase, dtype=np.float64)
    cells = np.floor((points - (phase if in_frame else column_min(points) - phase)) / voxel).astype(np.int64)
    cells -= column_min(cells)
    dims = column_max(cells) + 1
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    return np.flatnonzero(~pd.Series(keys, copy=False).duplicated(keep="first").to_numpy())


def deduplicate(points: np.ndarray, normals: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Drop points that fall within ``tolerance`` of an earlier one (same grid cell)."""
    # Cells centred on the lattice the samples share (multiples of the spacing from the cloud's corner, a vertex
    # of the design): a point and its copy from the neighbouring triangle, or the same point from a mesh whose
    # vertices were rounded (STL's float32), fall in one cell instead of straddling a boundary.
    first = voxel_downsample(points, tolerance, phase=tolerance / 2)
    return points[first], normals[first]


def virtual_cloud(elements: list[ElementMesh] | tuple[ElementMesh, ...], spacing: float) -> VirtualCloud:
    """Sample every element's surfaces; labels index the element order given."""
    # Elements are sampled apart, two at a time (numpy and pandas' hashing release the lock; the same samples).
    with ThreadPoolExecutor(2) as pool:
        sampled = list(pool.map(lambda e: sample_triangles(e.vertices, e.faces, spacing), elements))
    points = [p for p, _ in sampled]
    normals = [n for _, n in sampled]
    labels = [np.full(len(p), index, dtype=np.int32) for index, p in enumerate(points)]
    return VirtualCloud(
        points=np.concatenate(points),
        labels=np.concatenate(labels),
        names=tuple(e.name for e in elements),
        normals=np.concatenate(normals),
    )
