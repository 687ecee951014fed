"""A part's convex collision pieces, exact where the shape allows, checked against the fit with its partner.

MuJoCo collides each mesh geom as its convex hull, so a concave part needs convex pieces
(docs/guides/own_objects.md, "Task families"). For a mesh pair there are no generator pieces, and the fit between
A and B (a plug's pins in 0.3 mm holes) is tighter than CoACD's hulls are accurate, so
:func:`collision_pieces` tries, in order:

1. the mesh itself when it is convex;
2. :func:`exact_pieces`: cut the solid along the planes of its reflex (concave) edges until every
   piece is convex (manifold3d's plane split; exact, so a polyhedral socket or toaster keeps its
   clearances); given up beyond ``max_pieces``;
3. CoACD through :func:`simassembly.families.collision.convex_parts` (and its disk cache) at a falling
   concavity threshold until the hulls intrude into the partner's surface by at most ``fit_tolerance``
   (:func:`intrusion`), which a curved, revolved part usually meets at the first threshold.

Lengths in metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import manifold3d as mf
import numpy as np
import trimesh

from ..families.collision import convex_parts
from .surface import sample_surface

CONVEX_VOLUME_RTOL = 1e-4  # a mesh within this relative volume of its hull is convex
MAX_EXACT_PIECES = 128
MAX_SPLITS = 400
MAX_REFLEX_EDGES = 400  # more reflex edges than this (a tessellated curved bore) go to CoACD at once
COACD_THRESHOLDS = (0.05, 0.02)
_PLANE_EPS = 1e-7  # [m] a reflex edge's ends this close to a plane lie in it
CUT_GAP = 1e-6  # each side of a cut is trimmed this share of the part's size off the plane (past a file's rounding)
REFLEX_MIN_ANGLE = 1e-3  # [rad]
MIN_PIECE_FRACTION = 1e-5  # pieces smaller than this share of the part's volume are dropped (slivers of a cut)


@dataclass(frozen=True)
class Pieces:
    """Convex pieces of one part and how they were made: ``method`` is "convex", "exact" or "coacd@<threshold>";
    ``intrusion`` [m]: how deep the pieces reach into the partner's surface, assembled."""

    pieces: tuple[trimesh.Trimesh, ...]
    method: str
    intrusion: float = 0.0


def _to_manifold(mesh: trimesh.Trimesh) -> mf.Manifold:
    return mf.Manifold(mf.Mesh64(vert_properties=np.ascontiguousarray(mesh.vertices, np.float64),
                                 tri_verts=np.ascontiguousarray(mesh.faces, np.uint64)))


def _to_trimesh(m: mf.Manifold) -> trimesh.Trimesh:
    """manifold3d's mesh as a trimesh, with the vertex sharing manifold3d records (its merge vectors)."""
    out = m.to_mesh64()
    faces = np.asarray(out.tri_verts, np.int64)
    merge_from, merge_to = np.asarray(out.merge_from_vert, np.int64), np.asarray(out.merge_to_vert, np.int64)
    if len(merge_from):  # vertices manifold3d keeps apart for their properties are one vertex of the solid
        remap = np.arange(len(out.vert_properties))
        remap[merge_from] = merge_to
        faces = remap[faces]
    tm = trimesh.Trimesh(np.asarray(out.vert_properties, float)[:, :3], faces, process=False)
    tm.remove_unreferenced_vertices()  # a stray vertex would swell the hull that the convexity test compares with
    return tm


def is_convex(mesh: trimesh.Trimesh) -> bool:
    """True when ``mesh`` fills its convex hull (to :data:`CONVEX_VOLUME_RTOL`)."""
    hull_volume = float(mf.Manifold.hull_points(np.ascontiguousarray(mesh.vertices[np.unique(mesh.faces)], np.float64)).volume())
    return hull_volume > 0 and float(mesh.volume) >= hull_volume * (1.0 - CONVEX_VOLUME_RTOL)


def _hull(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The convex hull as a closed mesh (manifold3d's hull: qhull's can leave a near-coplanar facet open)."""
    return _to_trimesh(mf.Manifold.hull_points(np.ascontiguousarray(mesh.vertices, np.float64)))


def _reflex(mesh: trimesh.Trimesh) -> np.ndarray:
    """Mask over ``mesh.face_adjacency``: the concave edges (neighbours within REFLEX_MIN_ANGLE of flat are not an edge:
    a file's rounding leaves such creases on flat faces)."""
    if not len(mesh.face_adjacency):
        return np.zeros(0, bool)
    return ~mesh.face_adjacency_convex & (mesh.face_adjacency_angles > REFLEX_MIN_ANGLE)


def _n_reflex(mesh: trimesh.Trimesh) -> int:
    return int(_reflex(mesh).sum())


def _best_cut(mesh: trimesh.Trimesh) -> tuple[np.ndarray, float] | None:
    """The plane (unit normal n, offset d: n.x = d) of a face at a reflex edge that holds the most reflex edges."""
    reflex = _reflex(mesh)
    if not reflex.any():
        return None
    edges = mesh.face_adjacency_edges[reflex]
    ends = mesh.vertices[edges]  # (E,2,3)
    lengths = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)
    faces = np.unique(mesh.face_adjacency[reflex].ravel())
    normals = mesh.face_normals[faces]
    offsets = np.einsum("ij,ij->i", normals, mesh.vertices[mesh.faces[faces, 0]])
    # planes that hold a reflex edge's two ends, scored by the length of reflex edge they hold
    dist = np.abs(np.einsum("pk,eik->pei", normals, ends) - offsets[:, None, None])  # (P,E,2)
    held = (dist <= _PLANE_EPS + 1e-9 * np.abs(offsets)[:, None, None]).all(axis=2)
    score = held.astype(float) @ lengths
    # only planes with material on both sides cut (a zero-thickness sheet that a coplanar split leaves on the
    # plane, as manifold3d does, must not be cut at again)
    side = mesh.vertices @ normals.T - offsets  # (V,P)
    cuts = (side > _PLANE_EPS).any(axis=0) & (side < -_PLANE_EPS).any(axis=0)
    if not cuts.any():
        return None
    score = np.where(cuts, score, -1.0)
    k = int(np.argmax(score))
    return normals[k], float(offsets[k])


def exact_pieces(mesh: trimesh.Trimesh, max_pieces: int = MAX_EXACT_PIECES) -> list[trimesh.Trimesh] | None:
    """Exact convex pieces of the closed ``mesh`` by recursive plane cuts at its reflex edges, or None when that
    takes more than ``max_pieces`` pieces (or :data:`MAX_SPLITS` cuts): curved concave shapes do."""
    if _n_reflex(mesh) > MAX_REFLEX_EDGES:  # a curved concave surface: cuts would multiply without end
        return None
    todo = list(_to_manifold(mesh).decompose())
    done: list[trimesh.Trimesh] = []
    min_volume = MIN_PIECE_FRACTION * float(mesh.volume)
    gap = CUT_GAP * float((mesh.bounds[1] - mesh.bounds[0]).max())
    splits = 0
    while todo:
        piece = todo.pop()
        if piece.volume() <= min_volume:
            continue
        tm = _to_trimesh(piece)
        if is_convex(tm):
            hull = _hull(tm)
            if not (hull.is_watertight and hull.is_convex and hull.volume > 0):  # a degenerate sliver's hull
                return None
            done.append(hull)
            if len(done) > max_pieces:
                return None
            continue
        cut = _best_cut(tm)
        splits += 1
        if cut is None or splits > MAX_SPLITS:
            return None
        n, d = cut
        # each side trimmed a hair off the plane: a face lying in the plane would otherwise stay on as a
        # zero-thickness sheet (manifold3d keeps coplanar faces attached), and a side may fall apart
        front = piece.trim_by_plane(n.tolist(), d + gap)
        back = piece.trim_by_plane((-n).tolist(), -d + gap)
        todo += [c for side in (front, back) for c in side.decompose()]
        if len(done) + len(todo) > max_pieces:
            return None
    return done


def _halfspaces(piece: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """(normals (K,3), offsets (K,)) with the piece = {x : normals @ x <= offsets}."""
    return np.asarray(piece.face_normals, float), np.einsum("ij,ij->i", piece.face_normals, piece.vertices[piece.faces[:, 0]])


def intrusion(pieces: Sequence[trimesh.Trimesh], partner: trimesh.Trimesh, n_points: int = 4000, seed: int = 0) -> float:
    """How deep [m] the convex ``pieces`` reach into the ``partner``'s surface: the largest depth of a partner surface
    point inside a piece (0 when none is inside; assembled parts only touch)."""
    pts = sample_surface(partner, n_points, seed).points
    worst = 0.0
    lo, hi = partner.bounds
    for piece in pieces:
        plo, phi = piece.bounds
        if np.any(plo > hi) or np.any(phi < lo):
            continue
        n, d = _halfspaces(piece)
        depth = (d[None, :] - pts @ n.T).min(axis=1)  # > 0 inside the piece
        worst = max(worst, float(depth.max()))
    return worst


def collision_pieces(mesh: trimesh.Trimesh, partner: trimesh.Trimesh | None = None, fit_tolerance: float = 0.0003,
                     max_pieces: int = MAX_EXACT_PIECES) -> Pieces:
    """Convex pieces of ``mesh``: itself if convex, else exact plane cuts, else CoACD refined until the hulls intrude
    into ``partner`` (assembled) by at most ``fit_tolerance`` [m] (the finest threshold's result is kept either way,
    with its intrusion recorded for the caller to judge)."""
    if is_convex(mesh):
        return Pieces((_hull(mesh),), "convex", 0.0)
    exact = exact_pieces(mesh, max_pieces)
    if exact is not None:
        return Pieces(tuple(exact), "exact", 0.0)
    best: Pieces | None = None
    for threshold in COACD_THRESHOLDS:
        hulls = convex_parts(mesh, threshold=threshold, preprocess="off")  # the mesh is closed already (repair.py)
        depth = intrusion(hulls, partner) if partner is not None else 0.0
        best = Pieces(tuple(hulls), f"coacd@{threshold:g}", depth)
        if depth <= fit_tolerance:
            break
    assert best is not None
    return best
