"""Which design surfaces could the scanner see on a date? Tells *not built* from *not visible*.

The trajectory is recovered from the scan itself: a mobile scanner leaves its densest ground returns under
the vehicle, so the density ridge of the scan in plan traces the drive; the sensor rides ``sensor_height``
above it. From sensor positions along that line, a design cell counts as observed when it faces the sensor,
lies within range and the beams' elevation span, is not hidden by its own element's other faces (ray cast
on the design meshes), and nothing the scan saw stands in front of it (a spherical depth map of the scan
from that position). Each cell gets a relative expected return density, sum of cos(incidence) / range^2.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..config import ScannerModel
from .arrays import column_max, column_min

VISIBILITY_THREADS = 2  # stations looked from at once


def estimate_trajectory(
    points: np.ndarray, sensor_height: float, cell: float = 1.0, bin_length: float = 2.0
) -> np.ndarray:
    """Sensor stations (K, 3) along the drive, from the scan's ground returns (points in any frame, z up).

    A spinning scanner leaves a ring of dense ground returns on both sides of the vehicle (its lowest beam
    meets the road a few metres out). Only the lowest returns of each plan cell count, so walls and parked
    trucks do not pull; the densest 3 % of cells give the drive's direction, and along it, bin by bin, their
    density-weighted centre gives its lateral position; the sensor rides ``sensor_height`` above the
    ground there. An approximation: one line per date, whatever the passes."""
    xy = points[:, :2]
    lo = column_min(xy)
    ij = np.floor((xy - lo) / cell).astype(np.int64)
    dims = column_max(ij) + 1
    keys = ij[:, 0] * dims[1] + ij[:, 1]
    n_cells = dims[0] * dims[1]
    floor = np.full(n_cells, np.inf)
    np.minimum.at(floor, keys, points[:, 2])
    low = points[:, 2] < floor[keys] + 0.3
    counts = np.bincount(keys[low], minlength=n_cells)
    occupied = np.flatnonzero(counts)
    dense = occupied[counts[occupied] >= np.quantile(counts[occupied], 0.97)]
    centres = np.column_stack([dense // dims[1], dense % dims[1]]) * cell + lo + cell / 2
    weights = counts[dense].astype(float)
    mean = np.average(centres, axis=0, weights=weights)
    _, _, vt = np.linalg.svd((centres - mean) * np.sqrt(weights)[:, None], full_matrices=False)
    axis = vt[0]
    lateral_axis = np.array([-axis[1], axis[0]])
    along_all = (xy - mean) @ axis
    along_dense = (centres - mean) @ axis
    # Ground returns within 3 m of a station, found among the low points sorted along the drive: a point
    # within 3 m in plan is within 3 m along it (the same set as testing every point, at a fraction of the cost).
    low_idx = np.flatnonzero(low)
    by_along = np.argsort(along_all[low_idx], kind="stable")
    low_idx = low_idx[by_along]
    low_along = along_all[low_idx]
    stations = []
    for start in np.arange(along_all.min(), along_all.max(), bin_length):
        in_bin = (along_dense >= start) & (along_dense < start + bin_length)
        if in_bin.any():
            lateral = np.average((centres[in_bin] - mean) @ lateral_axis, weights=weights[in_bin])
        else:
            lateral = np.average((centres - mean) @ lateral_axis, weights=weights)
        plan = mean + (start + bin_length / 2) * axis + lateral * lateral_axis
        plan_along = float((plan - mean) @ axis)
        lo_pos, hi_pos = np.searchsorted(low_along, [plan_along - 3.0 - 1e-6, plan_along + 3.0 + 1e-6])
        window = low_idx[lo_pos:hi_pos]
        near = window[np.linalg.norm(xy[window] - plan, axis=1) < 3.0]
        if len(near) < 10:
            continue
        stations.append([plan[0], plan[1], np.median(points[near, 2]) + sensor_height])
    return np.asarray(stations, dtype=float).reshape(-1, 3)


def _bin_counts(model: ScannerModel) -> tuple[int, int]:
    return int(round(360 / model.azimuth_bin_deg)), int(np.ceil(180.0 / model.elevation_bin_deg)) + 1


def _spherical(vectors: np.ndarray, model: ScannerModel):
    """Range, elevation (degrees) and angular bin (azimuth-major, dense in [0, n_az * n_el)) of each vector."""
    r = np.linalg.norm(vectors, axis=1)
    az = np.degrees(np.arctan2(vectors[:, 1], vectors[:, 0]))
    el = np.degrees(np.arcsin(np.clip(vectors[:, 2] / np.maximum(r, 1e-9), -1, 1)))
    n_az, n_el = _bin_counts(model)
    a = np.floor((az + 180.0) / model.azimuth_bin_deg).astype(np.int64) % n_az
    e = np.floor((el + 90.0) / model.elevation_bin_deg).astype(np.int64)
    return r, el, a * n_el + e


def observation_weight(
    cell_centres: np.ndarray,
    cell_normals: np.ndarray,
    cell_elements: np.ndarray,
    scan: np.ndarray,
    stations: np.ndarray,
    model: ScannerModel,
    self_occlusion=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per cell, two sums over stations of cos(incidence) / range^2:

    - ``clear``: stations with nothing in front of the cell (a built cell there would return points);
    - ``through``: stations whose beam in that direction went *past* the cell's place (a return farther
      away, or none above the horizon: sky): only these prove the place empty. No return below the
      horizon proves nothing (water, long range). A cell with fill or a form flush against it has a
      return right at its place — neither built concrete nor proof of absence.

    ``self_occlusion(origins, targets, elements) -> bool mask`` (optional) tells when a ray from a station
    to a cell first hits its own element elsewhere (a back face when the element is complete)."""
    weight = np.zeros(len(cell_centres))
    through = np.zeros(len(cell_centres))

    def sight(station):
        """The cells this station could see (nothing the scan saw in front of them), which of those its beams
        went past, and their cos(incidence) / range^2."""
        v = cell_centres - station
        r, el, cbins = _spherical(v, model)
        cos_inc = -np.einsum("ij,ij->i", v, cell_normals) / np.maximum(r, 1e-9)
        candidate = (
            (cos_inc > 0.05) & (r < model.max_range) & (el <= model.elevation_max_deg) & (el >= model.elevation_min_deg)
        )
        idx = np.flatnonzero(candidate)
        if len(idx) == 0:
            return None
        # Depth map of the scan seen from this station: the nearest return per (narrow) angular bin. Any
        # surface the scan saw in front of a cell along this direction hides the cell from this station;
        # a nearest return beyond the cell's place means this direction saw through it. The bins are dense
        # integers, so the map is a table filled by an unbuffered minimum (no sort) and read by index.
        r_scan, _, bins = _spherical(scan - station, model)
        depth_map = np.full(int(np.prod(_bin_counts(model))), np.inf)
        np.minimum.at(depth_map, bins, r_scan)
        depth = depth_map[cbins[idx]]
        has_return = np.isfinite(depth)
        blocked = has_return & (depth < r[idx] - model.occluder_margin)
        # No return below the horizon proves nothing (water, long range); above it the beam went to the sky.
        beyond = (has_return & (depth > r[idx] + model.occluder_margin)) | (~has_return & (el[idx] > 0.5))
        idx, beyond = idx[~blocked], beyond[~blocked]
        return idx, beyond, cos_inc[idx] / r[idx] ** 2

    # Stations are looked from side by side (numpy's loops release the GIL: 2 threads, ~1.6x on 2 cores);
    # their sums are added in station order, as one after the other would, so the result does not change.
    with ThreadPoolExecutor(max_workers=VISIBILITY_THREADS) as pool:
        for station, seen in zip(stations, pool.map(sight, stations)):
            if seen is None:
                continue
            idx, beyond, gain = seen
            if self_occlusion is not None and len(idx):
                visible = ~self_occlusion(
                    np.broadcast_to(station, (len(idx), 3)), cell_centres[idx], cell_elements[idx]
                )
                idx, beyond, gain = idx[visible], beyond[visible], gain[visible]
            weight[idx] += gain
            through[idx[beyond]] += gain[beyond]
    return weight, through


def mesh_self_occlusion(meshes: list[tuple[np.ndarray, np.ndarray]], margin: float = 0.05):
    """A self_occlusion callable over the design meshes (one per element, index = element label), by open3d
    ray casting: True where the first hit on the way to the cell is the same element, ``margin`` short of it."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    geometry_element = {}
    for element, (vertices, faces) in enumerate(meshes):
        gid = scene.add_triangles(
            o3d.core.Tensor(np.asarray(vertices, np.float32)), o3d.core.Tensor(np.asarray(faces, np.uint32))
        )
        geometry_element[gid] = element
    lookup = np.full(max(geometry_element) + 2, -1, dtype=np.int64)
    for gid, element in geometry_element.items():
        lookup[gid] = element

    def hidden(origins: np.ndarray, targets: np.ndarray, elements: np.ndarray) -> np.ndarray:
        direction = targets - origins
        distance = np.linalg.norm(direction, axis=1)
        rays = np.hstack([origins, direction / distance[:, None]]).astype(np.float32)
        hit = scene.cast_rays(o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy()
        gid = hit["geometry_ids"].numpy().astype(np.int64)
        gid = np.where(gid >= len(lookup) - 1, len(lookup) - 1, gid)
        return (lookup[gid] == elements) & (t < distance - margin)

    return hidden
