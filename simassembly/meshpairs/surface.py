"""Surface samples and point-to-mesh queries in numpy (no spatial-index package needed).

* :func:`sample_surface`: area-weighted points on a mesh with their face normals, seeded.
* :func:`winding_number`: the generalised winding number of points w.r.t. a closed mesh (1 inside,
  0 outside; exact for watertight meshes, robust near the surface).
* :class:`SurfaceDistance`: unsigned distance from points to a mesh's surface, exact (closest point on
  the triangles found by a k-d tree over triangle centres).

Lengths in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

_CHUNK = 4_000_000  # point-triangle evaluations per numpy batch (memory: ~100 MB of float64)


@dataclass(frozen=True)
class SurfaceSample:
    """Points on a surface [m] (N,3) and the unit outward normal of the face each lies on (N,3)."""

    points: np.ndarray
    normals: np.ndarray


def sample_surface(mesh: trimesh.Trimesh, count: int, seed: int = 0) -> SurfaceSample:
    """``count`` area-weighted surface points of ``mesh`` and their face normals (deterministic for ``seed``)."""
    pts, faces = trimesh.sample.sample_surface(mesh, int(count), seed=seed)
    return SurfaceSample(np.asarray(pts, float), np.asarray(mesh.face_normals[faces], float))


def winding_number(points: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """Generalised winding number of each point (M,) for a closed, outward-oriented mesh: ~1 inside, ~0 outside.

    Sum of the signed solid angles of the triangles seen from the point (van Oosterom and Strackee) over 4 pi.
    """
    p = np.asarray(points, float).reshape(-1, 3)
    tri = np.asarray(mesh.triangles, float)
    out = np.zeros(len(p))
    step = max(1, _CHUNK // max(len(tri), 1))
    for i in range(0, len(p), step):
        q = p[i : i + step, None, None, :]  # (m,1,1,3)
        r = tri[None] - q  # (m,F,3,3)
        a, b, c = r[:, :, 0], r[:, :, 1], r[:, :, 2]
        la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
        det = np.einsum("mfi,mfi->mf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("mfi,mfi->mf", a, b) * lc + np.einsum("mfi,mfi->mf", b, c) * la
               + np.einsum("mfi,mfi->mf", c, a) * lb)
        out[i : i + step] = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)
    return out


def closest_point_on_triangles(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Closest point of each triangle ``tri[k]`` (K,3,3) to the point ``p[k]`` (K,3): Ericson's region test, vectorised."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ki,ki->k", ab, ap), np.einsum("ki,ki->k", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ki,ki->k", ab, bp), np.einsum("ki,ki->k", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ki,ki->k", ab, cp), np.einsum("ki,ki->k", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v_in, w_in = vb * denom, vc * denom
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    out = a + ab * v_in[:, None] + ac * w_in[:, None]  # inside the face
    # edge and vertex regions, from the most general to the most specific (later assignments win)
    m_bc = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
    out[m_bc] = (b + (c - b) * t_bc[:, None])[m_bc]
    m_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    out[m_ac] = (a + ac * t_ac[:, None])[m_ac]
    m_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    out[m_ab] = (a + ab * t_ab[:, None])[m_ab]
    m_c = (d6 >= 0) & (d5 <= d6)
    out[m_c] = c[m_c]
    m_b = (d3 >= 0) & (d4 <= d3)
    out[m_b] = b[m_b]
    m_a = (d1 <= 0) & (d2 <= 0)
    out[m_a] = a[m_a]
    bad = ~np.isfinite(out).all(axis=1)  # a degenerate (zero-area) triangle: its nearest vertex
    if bad.any():
        verts = tri[bad]
        k = np.argmin(np.linalg.norm(verts - p[bad, None], axis=-1), axis=1)
        out[bad] = verts[np.arange(len(k)), k]
    return out


class SurfaceDistance:
    """Exact unsigned distance [m] from points to a mesh's surface.

    A k-d tree over the triangles' centres gives, for each query, every triangle whose centre lies within
    (an upper bound on the distance) + (the largest centre-to-vertex radius); the closest point is then
    exact over those.
    """

    def __init__(self, mesh: trimesh.Trimesh, seed: int = 0):
        self.mesh = mesh
        # long triangles split (same surface) so that a query's candidates are few: their radius bounds the search
        diag = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0])) if len(mesh.faces) else 0.0
        if diag > 0:
            v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=diag / 40.0, max_iter=12)
            self.triangles = np.asarray(v, float)[np.asarray(f)]
        else:
            self.triangles = np.asarray(mesh.triangles, float)
        self.centres = self.triangles.mean(axis=1)
        self.radius = float(np.linalg.norm(self.triangles - self.centres[:, None], axis=-1).max())
        self._tree = cKDTree(self.centres)
        # surface points to bound each query's distance from above before the exact pass
        n = int(np.clip(20 * len(self.triangles), 2000, 60000))
        self._bound = cKDTree(sample_surface(mesh, n, seed).points) if len(self.triangles) else None

    def __call__(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, float).reshape(-1, 3)
        if self._bound is None or not len(p):
            return np.full(len(p), np.inf)
        upper, _ = self._bound.query(p)
        out = upper.copy()
        # batches of queries: their candidate triangles flattened into one vectorised closest-point pass
        step = 256
        for i in range(0, len(p), step):
            q, u = p[i : i + step], upper[i : i + step]
            lists = self._tree.query_ball_point(q, u + self.radius + 1e-12)
            counts = np.fromiter((len(c) for c in lists), int, len(lists))
            if not counts.sum():
                continue
            idx = np.fromiter((j for c in lists for j in c), int, int(counts.sum()))
            owner = np.repeat(np.arange(len(q)), counts)
            cp = closest_point_on_triangles(q[owner], self.triangles[idx])
            d = np.linalg.norm(cp - q[owner], axis=1)
            best = np.full(len(q), np.inf)
            np.minimum.at(best, owner, d)
            out[i : i + step] = np.minimum(u, best)
        return out
