"""Small closed solids for the simulator: convex polyhedra from half-spaces and extruded polygons (prisms).

Meshes are coarse, as a BIM export would be (a box is 12 triangles), closed and wound counter-clockwise
seen from outside (outward normals). Everything is float64 metres in the design frame.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

Mesh = tuple[np.ndarray, np.ndarray]  # (vertices (V, 3) float64, faces (F, 3) int64)

_EPS = 1e-9


# ------------------------------------------------------------------------------------------ mesh helpers


def mesh_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume of a closed mesh (positive when normals point outward)."""
    t = vertices[faces]
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def merge_meshes(meshes: list[Mesh]) -> Mesh:
    """Concatenate meshes into one (vertex indices shifted)."""
    meshes = [m for m in meshes if m is not None and len(m[1])]
    if not meshes:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    vs, fs, n = [], [], 0
    for v, f in meshes:
        vs.append(np.asarray(v, dtype=np.float64))
        fs.append(np.asarray(f, dtype=np.int64) + n)
        n += len(v)
    return np.vstack(vs), np.vstack(fs)


def hull_mesh(points: np.ndarray) -> Mesh:
    """Convex hull of points as an outward-wound triangle mesh over the hull vertices only."""
    pts = np.unique(np.round(np.asarray(points, dtype=np.float64), 9), axis=0)
    hull = ConvexHull(pts)
    used = np.unique(hull.simplices)
    remap = np.full(len(pts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    vertices = pts[used]
    faces = remap[hull.simplices]
    # Orient every triangle along its facet's outward normal (qhull's winding is arbitrary).
    t = vertices[faces]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    flip = np.einsum("ij,ij->i", n, hull.equations[:, :3]) < 0
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return vertices, faces


def face_groups(
    vertices: np.ndarray, faces: np.ndarray, decimals: int = 6
) -> list[tuple[np.ndarray, float, np.ndarray]]:
    """Planar faces of a mesh: (unit normal, plane offset n.p, vertex coordinates) per coplanar group."""
    t = vertices[faces]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    length = np.linalg.norm(n, axis=1)
    ok = length > 1e-12
    n = n[ok] / length[ok, None]
    d = np.einsum("ij,ij->i", n, t[ok, 0])
    key = np.round(np.column_stack([n, d]), decimals)
    groups = []
    uniq, inverse = np.unique(key, axis=0, return_inverse=True)
    fo = faces[ok]
    for g in range(len(uniq)):
        idx = np.unique(fo[inverse.ravel() == g])
        normal = uniq[g, :3] / np.linalg.norm(uniq[g, :3])
        groups.append((normal, float(uniq[g, 3]), vertices[idx]))
    return groups


def box(lo, hi) -> ConvexSolid:
    """Axis-aligned box as a convex solid."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    eye = np.eye(3)
    return ConvexSolid(np.vstack([eye, -eye]), np.concatenate([hi, -lo]))


# ------------------------------------------------------------------------------------------ solids


@dataclass(frozen=True)
class ConvexSolid:
    """{p : A p <= b}, a bounded convex polyhedron."""

    A: np.ndarray  # (m, 3)
    b: np.ndarray  # (m,)

    def __post_init__(self):
        A = np.asarray(self.A, dtype=np.float64).reshape(-1, 3)
        b = np.asarray(self.b, dtype=np.float64).reshape(-1)
        norm = np.linalg.norm(A, axis=1)
        object.__setattr__(self, "A", A / norm[:, None])
        object.__setattr__(self, "b", b / norm)

    def vertices(self) -> np.ndarray:
        """Corner points: every feasible intersection of three planes (brute force; m is small)."""
        pts = []
        for i, j, k in itertools.combinations(range(len(self.b)), 3):
            M = self.A[[i, j, k]]
            if abs(np.linalg.det(M)) < 1e-10:
                continue
            p = np.linalg.solve(M, self.b[[i, j, k]])
            if np.all(self.A @ p <= self.b + 1e-7):
                pts.append(p)
        if len(pts) < 4:
            return np.zeros((0, 3))
        return np.unique(np.round(np.array(pts), 9), axis=0)

    def mesh(self) -> Mesh:
        pts = self.vertices()
        if len(pts) < 4:
            return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
        return hull_mesh(pts)

    def with_halfspace(self, normal, offset) -> ConvexSolid:
        return ConvexSolid(np.vstack([self.A, np.asarray(normal, dtype=np.float64)]), np.append(self.b, offset))

    def clip(self, direction, lo: float, hi: float) -> ConvexSolid | None:
        """The part whose coordinate along ``direction`` lies in [lo, hi] of the solid's extent (fractions)."""
        d = np.asarray(direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        t = self.vertices() @ d
        tmin, tmax = t.min(), t.max()
        if hi - lo <= 1e-9:
            return None
        solid = self
        if lo > 0:
            solid = solid.with_halfspace(-d, -(tmin + lo * (tmax - tmin)))
        if hi < 1:
            solid = solid.with_halfspace(d, tmin + hi * (tmax - tmin))
        return solid


def _ear_clip(poly2d: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangulate a simple counter-clockwise polygon (O(n^3), n is tiny)."""
    idx = list(range(len(poly2d)))
    tris = []

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    guard = 0
    while len(idx) > 3 and guard < 10_000:
        guard += 1
        for k in range(len(idx)):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % len(idx)]
            a, b, c = poly2d[i0], poly2d[i1], poly2d[i2]
            if cross(a, b, c) <= _EPS:
                continue  # reflex or degenerate corner
            inside = False
            for j in idx:
                if j in (i0, i1, i2):
                    continue
                p = poly2d[j]
                if cross(a, b, p) >= -_EPS and cross(b, c, p) >= -_EPS and cross(c, a, p) >= -_EPS:
                    inside = True
                    break
            if not inside:
                tris.append((i0, i1, i2))
                idx.pop(k)
                break
        else:
            raise ValueError("polygon could not be triangulated (not simple?)")
    tris.append(tuple(idx))
    return tris


@dataclass(frozen=True)
class PrismSolid:
    """A planar polygon (3D vertices, in order) extruded along a vector; the polygon may be non-convex."""

    profile: np.ndarray  # (n, 3)
    extrusion: np.ndarray  # (3,)

    def __post_init__(self):
        object.__setattr__(self, "profile", np.asarray(self.profile, dtype=np.float64).reshape(-1, 3))
        object.__setattr__(self, "extrusion", np.asarray(self.extrusion, dtype=np.float64).reshape(3))

    def _frame(self):
        p = self.profile
        c = p.mean(axis=0)
        n = np.zeros(3)
        for i in range(len(p)):  # Newell's normal
            a, b = p[i] - c, p[(i + 1) % len(p)] - c
            n += np.cross(a, b)
        n /= np.linalg.norm(n)
        e1 = p[1] - p[0]
        e1 -= n * (e1 @ n)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        return c, n, e1, e2

    def vertices(self) -> np.ndarray:
        return np.vstack([self.profile, self.profile + self.extrusion])

    def mesh(self) -> Mesh:
        c, n, e1, e2 = self._frame()
        p = self.profile
        if n @ self.extrusion < 0:  # make the polygon counter-clockwise seen from the extrusion side
            p = p[::-1]
            n = -n
            e2 = -e2
        uv = np.column_stack([(p - c) @ e1, (p - c) @ e2])
        tris = np.array(_ear_clip(uv), dtype=np.int64)
        m = len(p)
        vertices = np.vstack([p, p + self.extrusion])
        bottom = tris[:, [0, 2, 1]]
        top = tris + m
        i = np.arange(m)
        j = (i + 1) % m
        sides = np.concatenate([np.column_stack([i, j, j + m]), np.column_stack([i, j + m, i + m])])
        faces = np.vstack([bottom, top, sides])
        if mesh_volume(vertices, faces) < 0:
            faces = faces[:, [0, 2, 1]]
        return vertices, faces

    def clip(self, direction, lo: float, hi: float) -> PrismSolid | None:
        """Clip along the extrusion only (``direction`` must be normal to the profile plane)."""
        _, n, _, _ = self._frame()
        d = np.asarray(direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        if abs(abs(d @ n) - 1) > 1e-6:
            raise NotImplementedError("a prism is clipped only along its profile normal")
        if hi - lo <= 1e-9:
            return None
        e = self.extrusion
        if d @ e >= 0:  # the profile is where the build starts
            return PrismSolid(self.profile + lo * e, (hi - lo) * e)
        return PrismSolid(self.profile + (1 - hi) * e, (hi - lo) * e)


Solid = ConvexSolid | PrismSolid


def formwork_skins(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    gap: float = 0.03,
    thickness: float = 0.02,
    overhang: float = 0.05,
    rise: float = 0.05,
    exclude_normal: np.ndarray | None = None,
    exclude_offset: float | None = None,
    max_normal_z: float = 0.35,
) -> list[Mesh]:
    """Thin form panels standing ``gap`` .. ``gap + thickness`` outside every (near-)vertical face.

    Each panel is the face pushed outward, widened by ``overhang`` sideways (so corners close) and raised
    ``rise`` above the face's top edge, as real forms stand proud of the pour line. The face lying on the
    plane (``exclude_normal``, ``exclude_offset``) — a construction joint against concrete already cast — gets
    no panel.
    """
    panels = []
    up = np.array([0.0, 0.0, 1.0])
    for normal, offset, pts in face_groups(vertices, faces):
        if abs(normal[2]) > max_normal_z:
            continue
        if (
            exclude_normal is not None
            and np.allclose(normal, exclude_normal, atol=1e-6)
            and abs(offset - exclude_offset) < 1e-6
        ):
            continue
        side = np.cross(normal, up)
        side /= np.linalg.norm(side)
        upv = up - normal * (up @ normal)
        upv /= np.linalg.norm(upv)
        c = pts.mean(axis=0)
        s = (pts - c) @ side
        u = (pts - c) @ upv
        grown = pts + np.sign(s)[:, None] * overhang * side + (u > 1e-6)[:, None] * rise * upv
        cloud = np.vstack([grown + gap * normal, grown + (gap + thickness) * normal])
        panels.append(hull_mesh(cloud))
    return panels
