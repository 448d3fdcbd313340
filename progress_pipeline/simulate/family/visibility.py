"""How much of an element the date's drives could see, and how much of that the site hid: the truth's
``screened_share`` (and ``top_share``) per element and date, by ray casting from the sensor's stations.

A sample of an element's design faces (not those turned down, nor those against another element of the
design: a seat under the deck, girder tops, a deck top under its parapets) is *open* from a station when it faces it
(cos incidence >= the lidar's grazing limit), lies within the lidar's range and its beams' elevation span,
and its own design solid does not hide it; it is *seen* when moreover nothing on site that date (ground,
fill, spoil, other elements, formwork, falsework, vehicles, vegetation, railings) stands between. Over the
samples open from at least one station, screened_share = 1 - seen area / open area; top_share = the share
of the seen area on upward faces. An element with no open area has neither (NaN).
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
import open3d.core as o3c

from ..lidar import ScannerConfig
from .design import Element
from .site import SiteScene

SAMPLE_SPACING = 0.4  # m between samples of the design faces
OFFSET = 0.01  # m: rays start this far off the face
UP_NZ = 0.7  # normal z above this: an upward face; below -UP_NZ: a face turned down (not counted)


def _scene(meshes) -> o3d.t.geometry.RaycastingScene:
    rs = o3d.t.geometry.RaycastingScene()
    for v, f in meshes:
        if len(f) == 0:
            continue
        m = o3d.t.geometry.TriangleMesh()
        m.vertex.positions = o3c.Tensor(np.ascontiguousarray(v, dtype=np.float32))
        m.triangle.indices = o3c.Tensor(np.ascontiguousarray(f, dtype=np.int32))
        rs.add_triangles(m)
    return rs


def face_samples(element: Element, spacing: float = SAMPLE_SPACING) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points, unit normals, areas) spread over the element's design faces that are not turned down: a fixed
    low-discrepancy pattern per triangle (no random draw: the truth is the same on every run)."""
    v, f = element.mesh
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(n, axis=1)
    ok = area > 1e-9
    tri, n, area = tri[ok], n[ok] / (2 * area[ok, None]), area[ok]
    keep = n[:, 2] >= -UP_NZ
    tri, n, area = tri[keep], n[keep], area[keep]
    counts = np.maximum(1, np.ceil(area / spacing**2).astype(int))
    pts, nrm, ar = [], [], []
    g = 1.32471795724474602596  # plastic number: the R2 sequence
    for t, nn, a, c in zip(tri, n, area, counts):
        k = np.arange(c) + 0.5
        u, w = np.mod(k / g, 1.0), np.mod(k / g**2, 1.0)
        flip = u + w > 1
        u[flip], w[flip] = 1 - u[flip], 1 - w[flip]
        pts.append(t[0] + u[:, None] * (t[1] - t[0]) + w[:, None] * (t[2] - t[0]))
        nrm.append(np.broadcast_to(nn, (c, 3)))
        ar.append(np.full(c, a / c))
    return np.vstack(pts), np.vstack(nrm), np.concatenate(ar)


def against_neighbours(elements: dict[str, Element], name: str, points: np.ndarray) -> np.ndarray:
    """Points (just off an element's face) inside another element's design solid: faces against a neighbour
    (a seat under the deck, girder tops, a deck under its parapets), never to be seen even when finished."""
    inside = np.zeros(len(points), dtype=bool)
    for other, el in elements.items():
        if other == name:
            continue
        for part in el.parts:
            inside |= np.all(points @ part.A.T <= part.b + 1e-6, axis=1)
    return inside


def screening(
    elements: dict[str, Element],
    scene: SiteScene,
    stations: np.ndarray,
    scanner: ScannerConfig | None = None,
) -> dict[str, tuple[float, float, float]]:
    """Element -> (screened_share, top_share, open area m²)."""
    cfg = scanner or ScannerConfig()
    site = _scene([(m.vertices, m.faces) for m in scene.meshes])
    elev_lo, elev_hi = np.radians(cfg.elevation_min_deg), np.radians(cfg.elevation_max_deg)
    out = {}
    for name, el in elements.items():
        pts, nrm, area = face_samples(el)
        against = against_neighbours(elements, name, pts + OFFSET * nrm)
        pts, nrm, area = pts[~against], nrm[~against], area[~against]
        alone = _scene([el.mesh])
        start = pts + OFFSET * nrm
        d = stations[None, :, :] - start[:, None, :]  # (P, S, 3) towards each station
        dist = np.linalg.norm(d, axis=2)
        u = d / np.maximum(dist[..., None], 1e-9)
        cos_inc = np.einsum("psk,pk->ps", u, nrm)
        elevation = np.arcsin(np.clip(-u[..., 2], -1.0, 1.0))  # of the beam leaving the sensor
        valid = (cos_inc >= cfg.grazing_cos) & (dist >= cfg.min_range) & (dist <= cfg.max_range)
        valid &= (elevation >= elev_lo) & (elevation <= elev_hi)
        ip, js = np.nonzero(valid)
        open_ = np.zeros(len(pts), dtype=bool)
        seen = np.zeros(len(pts), dtype=bool)
        if len(ip):
            rays = np.hstack([start[ip], u[ip, js]]).astype(np.float32)
            far = dist[ip, js] - 0.05
            clear_self = alone.cast_rays(o3c.Tensor(rays))["t_hit"].numpy() >= far
            ip, js, rays, far = ip[clear_self], js[clear_self], rays[clear_self], far[clear_self]
            open_[ip] = True
            if len(ip):
                clear = site.cast_rays(o3c.Tensor(rays))["t_hit"].numpy() >= far
                seen[ip[clear]] = True
        open_area = float(area[open_].sum())
        seen_area = float(area[seen].sum())
        if open_area < 1e-6:
            out[name] = (float("nan"), float("nan"), 0.0)
            continue
        up = nrm[:, 2] > UP_NZ
        top = float(area[seen & up].sum()) / seen_area if seen_area > 0 else float("nan")
        out[name] = (1.0 - seen_area / open_area, top, open_area)
    return out
