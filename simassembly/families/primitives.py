"""Shared helpers of the pair generators: parameter sampling, meshes and their exact convex pieces.

One home for the shapes every generator builds from:

* Convex solids: :func:`hull`, :func:`box`, :func:`prism` (a convex polygon
  extruded along an axis), :func:`clip_polygon` (a convex polygon cut by a
  half-plane, still convex).
* Solids of revolution about canonical z: :func:`revolve` (a closed (r, z)
  profile -> watertight mesh) and :func:`revolved_pieces` (convex (r, z)
  polygons -> exact convex pieces: a polygon touching the axis gives one
  piece, an annular one gives ``segments`` wedges).
* Booleans through manifold3d: :func:`union`, :func:`difference`,
  :func:`intersection_volume`.
* :func:`pocketed_prism`: a convex-footprint block with a rectangular pocket
  from the top (toaster, bread rack), with its exact convex pieces.
* :func:`top_down_rotation`: TCP orientation for a grasp from above.

Lengths in metres. Every mesh returned is watertight with outward normals.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

from ..geometry import rot_y, rot_z

# ------------------------------------------------------------------- convex solids


def hull(points: np.ndarray) -> trimesh.Trimesh:
    """Convex hull of a point set as a watertight trimesh."""
    m = trimesh.convex.convex_hull(np.asarray(points, dtype=float))
    m.merge_vertices()
    return m


def box(lo: Sequence[float], hi: Sequence[float]) -> trimesh.Trimesh:
    """Axis-aligned box between corners ``lo`` and ``hi`` [m]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return hull(c)


_AXIS = {"x": 0, "y": 1, "z": 2}


def prism(polygon: np.ndarray, lo: float, hi: float, axis: str = "z") -> trimesh.Trimesh:
    """A convex 2D polygon extruded from ``lo`` to ``hi`` along ``axis``.

    The polygon's two coordinates are the remaining axes in cyclic order
    (axis z: (x, y); axis x: (y, z); axis y: (z, x)).
    """
    poly = np.asarray(polygon, float)
    a = _AXIS[axis]
    u, v = (a + 1) % 3, (a + 2) % 3
    pts = np.zeros((2 * len(poly), 3))
    for i, h in enumerate((lo, hi)):
        blk = pts[i * len(poly) : (i + 1) * len(poly)]
        blk[:, u], blk[:, v], blk[:, a] = poly[:, 0], poly[:, 1], h
    return hull(pts)


def clip_polygon(polygon: np.ndarray, normal: Sequence[float], offset: float) -> np.ndarray:
    """Keep the part of a convex polygon where ``normal . p <= offset`` (Sutherland-Hodgman, one plane)."""
    poly = np.asarray(polygon, float)
    n = np.asarray(normal, float)
    d = poly @ n - offset
    out = []
    for i in range(len(poly)):
        p, q, dp, dq = poly[i], poly[(i + 1) % len(poly)], d[i], d[(i + 1) % len(poly)]
        if dp <= 0:
            out.append(p)
        if (dp < 0 < dq) or (dq < 0 < dp):
            out.append(p + (q - p) * dp / (dp - dq))
    return np.array(out)


def chamfered_rect(half_x: float, half_y: float, chamfer: float) -> np.ndarray:
    """Counter-clockwise octagon: a rectangle with its corners cut by ``chamfer`` [m]."""
    c = min(chamfer, 0.99 * min(half_x, half_y))
    return np.array(
        [
            [half_x - c, -half_y],
            [half_x, -half_y + c],
            [half_x, half_y - c],
            [half_x - c, half_y],
            [-half_x + c, half_y],
            [-half_x, half_y - c],
            [-half_x, -half_y + c],
            [-half_x + c, -half_y],
        ]
    )


# ---------------------------------------------------------------------- revolution


def revolve(profile_rz: np.ndarray, sections: int = 64) -> trimesh.Trimesh:
    """Revolve an (r, z) profile about canonical z into a watertight solid.

    The profile is an open polyline whose first and last points lie on the
    axis (r = 0); it bounds the solid's half cross-section.
    """
    p = np.asarray(profile_rz, float)
    if abs(p[0, 0]) > 1e-12 or abs(p[-1, 0]) > 1e-12:
        raise ValueError("revolve: the profile must start and end on the axis")
    m = trimesh.creation.revolve(p, sections=sections)
    m.merge_vertices()
    if m.volume < 0:
        m.invert()
    assert m.is_watertight, "revolved profile is not watertight"
    return m


def revolved_pieces(polygons_rz: Sequence[np.ndarray], segments: int = 16, area_preserving: bool = True) -> list[trimesh.Trimesh]:
    """Exact convex pieces of the solid swept by convex (r, z) polygons about z.

    A polygon that touches the axis (min r == 0) sweeps a convex solid: one
    piece (its hull over ``segments`` angles). An annular polygon gives
    ``segments`` wedges, each the hull of the polygon at two neighbouring
    angles; a wedge's inner face is a chord, so it stands proud of the true
    inner surface by about ``r_in * (1 - cos(pi / segments))``.

    ``area_preserving``: radii are scaled by ``sqrt(t / sin t)`` (t = 2 pi /
    segments) so a ring of vertices bounds the circle's area: vertices stand
    out by ~t^2/12 * r and chord midpoints fall short by ~t^2/24 * r, instead
    of every chord lying inside (a net volume loss of ~2.5% at 16
    segments). For wedges this cuts the inner chord's protrusion by 2/3.
    """
    out: list[trimesh.Trimesh] = []
    ang = 2 * np.pi * np.arange(segments) / segments
    t = 2 * np.pi / segments
    scale = float(np.sqrt(t / np.sin(t))) if area_preserving else 1.0
    for poly in polygons_rz:
        poly = np.asarray(poly, float)
        r, z = poly[:, 0] * scale, poly[:, 1]
        if r.min() <= 1e-12:
            pts = [np.stack([ri * np.cos(ang), ri * np.sin(ang), np.full(segments, zi)], 1) for ri, zi in zip(r, z, strict=False)]
            out.append(hull(np.concatenate(pts)))
            continue
        for k in range(segments):
            a0, a1 = ang[k], ang[k] + 2 * np.pi / segments
            pts = np.concatenate([np.stack([r * np.cos(a), r * np.sin(a), z], 1) for a in (a0, a1)])
            out.append(hull(pts))
    return out


# ------------------------------------------------------------------------ booleans


def union(meshes: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Boolean union (manifold3d), watertight."""
    m = trimesh.boolean.union(list(meshes), engine="manifold")
    assert m.is_watertight
    return m


def difference(a: trimesh.Trimesh, b: trimesh.Trimesh | Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """``a`` minus ``b`` (one mesh or several), manifold3d, watertight."""
    bs = [b] if isinstance(b, trimesh.Trimesh) else list(b)
    m = trimesh.boolean.difference([a, *bs], engine="manifold")
    assert m.is_watertight
    return m


def intersection_volume(a: trimesh.Trimesh, b: trimesh.Trimesh) -> float:
    """Volume [m^3] of the overlap of two watertight meshes (0 when disjoint)."""
    if not np.all(a.bounds[0] <= b.bounds[1]) or not np.all(b.bounds[0] <= a.bounds[1]):
        return 0.0
    m = trimesh.boolean.intersection([a, b], engine="manifold")
    if len(m.faces) == 0:
        return 0.0
    with np.errstate(invalid="ignore", divide="ignore"):  # trimesh divides by a zero volume for slivers
        return float(abs(m.volume))


# -------------------------------------------------------------------- pocket block


def pocketed_prism(
    footprint: np.ndarray, height: float, pocket_half_x: float, pocket_half_y: float, pocket_depth: float
) -> tuple[trimesh.Trimesh, list[trimesh.Trimesh]]:
    """A block (convex ``footprint`` in xy, z in [0, height]) with a centred box pocket from the top.

    Returns the watertight mesh and its exact convex pieces: the floor slab
    below the pocket and the four walls around it (footprint clipped by the
    pocket's side planes), 5 convex prisms.
    """
    fp = np.asarray(footprint, float)
    floor_z = height - pocket_depth
    hx, hy = pocket_half_x, pocket_half_y
    body = prism(fp, 0.0, height)
    pocket = box([-hx, -hy, floor_z], [hx, hy, height + 0.01])
    mesh = difference(body, pocket)
    pieces = [prism(fp, 0.0, floor_z)]
    pieces.append(prism(clip_polygon(fp, [1, 0], -hx), floor_z, height))  # x <= -hx
    pieces.append(prism(clip_polygon(fp, [-1, 0], -hx), floor_z, height))  # x >= hx
    mid = clip_polygon(clip_polygon(fp, [1, 0], hx), [-1, 0], hx)  # |x| <= hx
    pieces.append(prism(clip_polygon(mid, [0, 1], -hy), floor_z, height))  # y <= -hy
    pieces.append(prism(clip_polygon(mid, [0, -1], -hy), floor_z, height))  # y >= hy
    return mesh, pieces


# ------------------------------------------------------------------------- grasps


def top_down_rotation(yaw: float = 0.0) -> np.ndarray:
    """TCP orientation in a part's frame for a grasp from above: TCP z = -z, TCP y = (sin yaw, cos yaw, 0).

    ``yaw = 0``: TCP y along canonical +y (closing across y); ``yaw = pi/2``:
    TCP y along canonical +x.
    """
    return rot_y(np.pi) @ rot_z(yaw)
