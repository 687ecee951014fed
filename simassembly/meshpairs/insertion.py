"""The direction in which A comes out of B, found from the parts' convex pieces (docs/guides/own_objects.md, "Mesh pairs").

For convex pieces A_i of A and B_j of B, A moved by a translation t meets B_j exactly when t lies in the
Minkowski difference M_ij = B_j - A_i, a convex polytope (the hull of the vertex differences). So A
moved along a unit direction d collides iff the ray {t d : t > 0} enters some M_ij: a slab test per
polytope, vectorised over every candidate direction at once. Assembled parts touch or (with
approximate pieces) overlap a little, so a polytope is entered only when the ray goes deeper than
``tolerance`` beyond where the origin already is.

Candidates: directions spread over the sphere, A's principal axes, the mesh's coordinate axes, given
extra ones (A's symmetry axis), and the contact normals between A and B with their cross products
(the axis of a peg in a hole is the cross product of its wall normals). The free ones form cones
(clusters); each cone's mean is scored by its *constrained travel*: how far A moves along it while B
still hems it in (a sideways move of ``slack`` meets B in most directions: a peg in a hole, not a part
sliding along a face), and the cone with the longest wins. The withdrawal is its free directions' mean,
refined in a small cone around it and snapped to a candidate axis within :data:`SNAP_DEG` (A's symmetry
axis within :data:`SYMMETRY_SNAP_DEG`). The insertion direction is its opposite. Lengths in metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from ..errors import ConfigError
from .surface import SurfaceDistance, sample_surface

SNAP_DEG = 3.0  # a withdrawal this close to a candidate axis (symmetry, principal, coordinate) is snapped onto it
SYMMETRY_SNAP_DEG = 5.0  # ... and this close to A's symmetry axis
NEAR_LONGEST = 0.8  # free directions with at least this share of the longest travel are averaged
N_SPHERE = 240
ENCLOSED_SIDES = 6  # of 8 sideways directions blocked: A is hemmed in
CONTACT_GAP = 0.0005  # [m] B's surface this close to A's is in contact


@dataclass(frozen=True)
class Insertion:
    """``withdrawal``: unit direction A leaves B along (mesh frame); ``insertion`` is its opposite.
    ``travel`` [m]: how far A moves along it while B still constrains it sideways; ``clearance`` [m]: the
    least sideways motion A has, assembled, before it meets B; ``free`` how many candidates were free of
    ``tried``."""

    withdrawal: np.ndarray
    travel: float
    clearance: float
    free: int
    tried: int

    @property
    def insertion(self) -> np.ndarray:
        return -self.withdrawal


@dataclass(frozen=True)
class _Polytope:
    normals: np.ndarray  # (K,3) unit outward
    offsets: np.ndarray  # (K,): the polytope is {x : normals @ x <= offsets}
    depth0: float  # how deep the origin lies inside (< 0: outside)
    lo: np.ndarray  # (3,) its bounding box
    hi: np.ndarray


def minkowski_polytopes(pieces_a: Sequence[trimesh.Trimesh], pieces_b: Sequence[trimesh.Trimesh]) -> list[_Polytope]:
    """One polytope per piece pair: the translations of A at which A's piece meets B's."""
    out = []
    verts_a = [np.asarray(p.convex_hull.vertices if len(p.vertices) > 64 else p.vertices, float) for p in pieces_a]
    verts_b = [np.asarray(p.convex_hull.vertices if len(p.vertices) > 64 else p.vertices, float) for p in pieces_b]
    for vb in verts_b:
        for va in verts_a:
            pts = (vb[:, None, :] - va[None, :, :]).reshape(-1, 3)
            try:
                hull = ConvexHull(pts)
            except QhullError:  # a flat difference: the pieces are flat, nothing to block with
                continue
            n, off = hull.equations[:, :3], -hull.equations[:, 3]
            out.append(_Polytope(n, off, float(off.min()), pts.min(axis=0), pts.max(axis=0)))
    return out


def _ray_intervals(dirs: np.ndarray, poly: _Polytope, grow: float, starts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """For each direction, the t-interval (lo, hi) in which the ray p + t d (t >= 0; p the origin or ``starts``' row)
    lies in the polytope grown by ``grow`` beyond the origin's own depth (empty when lo >= hi)."""
    b = poly.offsets - max(poly.depth0, 0.0) + grow  # (K,)
    b = b[None, :] if starts is None else b[None, :] - starts @ poly.normals.T  # (1 or D, K)
    a = dirs @ poly.normals.T  # (D,K)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = b / a
    lo = np.where(a < 0, ratio, -np.inf).max(axis=1)
    hi = np.where(a > 0, ratio, np.inf).min(axis=1)
    lo = np.maximum(lo, 0.0)
    parallel_out = ((np.abs(a) <= 1e-12) & (b <= 0)).any(axis=1)
    hi = np.where(parallel_out, -np.inf, hi)
    return lo, hi


def blocked(dirs: np.ndarray, polytopes: Sequence[_Polytope], tolerance: float, starts: np.ndarray | None = None,
            reach: float = math.inf) -> np.ndarray:
    """(D,) bool: moving A along each direction (from the assembled pose, or displaced by ``starts``' rows) takes it more
    than ``tolerance`` deeper into some polytope within ``reach`` [m]."""
    out = np.zeros(len(dirs), bool)
    box = None
    if starts is not None and math.isfinite(reach):  # only polytopes that the short rays' box meets can block them
        ends = starts + reach * dirs
        box = (np.minimum(starts, ends).min(axis=0) - tolerance, np.maximum(starts, ends).max(axis=0) + tolerance)
    for poly in polytopes:
        if box is not None and (np.any(poly.lo > box[1]) or np.any(poly.hi < box[0])):
            continue
        lo, hi = _ray_intervals(dirs, poly, -tolerance, starts)
        out |= (hi > lo) & (lo < reach)
    return out


def constrained_travel(d: np.ndarray, polytopes: Sequence[_Polytope], slack: float, tolerance: float, length: float) -> float:
    """How far [m] A moves along ``d`` (up to ``length``) while B hems it in: at each step a sideways move of ``slack``
    meets B in at least ENCLOSED_SIDES of 8 directions (a peg in its hole; not a part sliding along a face)."""
    d = np.asarray(d, float) / np.linalg.norm(d)
    u = np.cross(d, [1.0, 0, 0] if abs(d[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    ang = np.linspace(0, 2 * math.pi, 8, endpoint=False)
    side = np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v  # (8,3)
    steps = np.arange(0.0, length + 1e-12, max(slack / 2.0, length / 40.0))
    starts = np.repeat(steps[:, None] * d, 8, axis=0)  # (S*8,3)
    dirs = np.tile(side, (len(steps), 1))
    hit = blocked(dirs, polytopes, tolerance, starts, reach=slack).reshape(len(steps), 8)
    enclosed = hit.sum(axis=1) >= ENCLOSED_SIDES
    if not enclosed[0]:
        return 0.0
    stop = np.flatnonzero(~enclosed)
    return float(steps[stop[0]] if len(stop) else steps[-1])


def first_contact(dirs: np.ndarray, polytopes: Sequence[_Polytope], tolerance: float) -> np.ndarray:
    """(D,) [m]: how far A moves along each direction before it goes ``tolerance`` into B (inf: never)."""
    out = np.full(len(dirs), np.inf)
    for poly in polytopes:
        lo, hi = _ray_intervals(dirs, poly, -tolerance)
        out = np.minimum(out, np.where(hi > lo, lo, np.inf))
    return out


def fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` near-uniform unit vectors (N,3)."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], 1)


def contact_normals(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh, gap: float = CONTACT_GAP, n_points: int = 3000,
                    seed: int = 0, max_clusters: int = 12) -> list[np.ndarray]:
    """B's outward normals where B's surface lies within ``gap`` of A's, clustered (most frequent first)."""
    sample = sample_surface(mesh_b, n_points, seed)
    lo, hi = mesh_a.bounds
    near_box = np.all((sample.points >= lo - gap) & (sample.points <= hi + gap), axis=1)
    if not near_box.any():
        return []
    pts, nrm = sample.points[near_box], sample.normals[near_box]
    d = SurfaceDistance(mesh_a, seed)(pts)
    nrm = nrm[d <= gap]
    clusters: list[list[np.ndarray]] = []
    for v in nrm:
        for c in clusters:
            if float(c[0] @ v) > math.cos(math.radians(8.0)):
                c.append(v)
                break
        else:
            clusters.append([v])
    clusters.sort(key=len, reverse=True)
    return [np.mean(c, axis=0) / np.linalg.norm(np.mean(c, axis=0)) for c in clusters[:max_clusters]]


def _unit_rows(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=1, keepdims=True)
    keep = n[:, 0] > 1e-9
    return v[keep] / n[keep]


def _cone(axis: np.ndarray, half_angle: float, n: int) -> np.ndarray:
    """``n`` directions spread within ``half_angle`` [rad] of ``axis``, axis included."""
    u = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    out = [axis]
    golden = math.pi * (3 - 5**0.5)
    for k in range(1, n):
        r = half_angle * math.sqrt(k / (n - 1))
        phi = k * golden
        out.append(math.cos(r) * axis + math.sin(r) * (math.cos(phi) * u + math.sin(phi) * v))
    return np.array(out)


def find_insertion(pieces_a: Sequence[trimesh.Trimesh], pieces_b: Sequence[trimesh.Trimesh], mesh_a: trimesh.Trimesh,
                   mesh_b: trimesh.Trimesh, extra_axes: Sequence[np.ndarray] = (), tolerance: float | None = None,
                   slack: float | None = None, given: np.ndarray | None = None, where: str = "pair") -> Insertion:
    """The withdrawal direction of A from B (both assembled, same frame), see the module docstring.

    ``tolerance`` [m]: how much deeper than assembled a move may go before it counts as a collision (default 0.2%
    of the pair's size, at least 0.1 mm); ``slack`` [m]: the sideways reach that counts as hemmed in (default 5% of
    the size, 3-15 mm). ``given``: an insertion direction from the pair's file, checked rather than searched
    (ConfigError when A cannot come out against it).
    """
    bounds = np.vstack([mesh_a.bounds, mesh_b.bounds])
    size = float((bounds.max(0) - bounds.min(0)).max())
    tol = max(1e-4, 0.002 * size) if tolerance is None else tolerance
    reach = float(np.clip(0.05 * size, 0.003, 0.015)) if slack is None else slack
    polys = minkowski_polytopes(pieces_a, pieces_b)
    if given is not None:
        w = -np.asarray(given, float) / np.linalg.norm(given)
        if blocked(w[None], polys, tol)[0]:
            stop = first_contact(w[None], polys, tol)[0]
            raise ConfigError(f"{where}: insertion_axis {np.round(-w, 4).tolist()}: A cannot come out of B against it "
                              f"(it meets B after {stop * 1000:.1f} mm); give the direction A moves in to assemble, "
                              "or leave the key out to have it found")
        return Insertion(w, constrained_travel(w, polys, reach, tol, _length(mesh_a, mesh_b)), _clearance(w, polys, tol), 1, 1)

    props = trimesh.Trimesh(mesh_a.vertices, mesh_a.faces, process=False)
    _, principal = np.linalg.eigh(props.moment_inertia)
    normals = contact_normals(mesh_a, mesh_b)
    crosses = [np.cross(a, b) for i, a in enumerate(normals) for b in normals[i + 1 :]]
    special = _unit_rows(np.array([*principal.T, *np.eye(3), *extra_axes, *normals, *crosses], float).reshape(-1, 3))
    special = np.vstack([special, -special])
    dirs = np.vstack([special, fibonacci_sphere(N_SPHERE)])
    free = ~blocked(dirs, polys, tol)
    if not free.any():
        raise ConfigError(f"{where}: A cannot be withdrawn from B along any of {len(dirs)} directions tried (it is locked "
                          "in, or the parts interpenetrate); give insertion_axis in pair.toml if it slides out along a "
                          "direction not tried")
    length = _length(mesh_a, mesh_b)
    axis = _choose(dirs[free], polys, reach, tol, length, mesh_a, mesh_b)
    # refine: the mean of the free directions packed around the first answer
    local = _cone(axis, math.radians(12.0), 61)
    local_free = local[~blocked(local, polys, tol)]
    if len(local_free):
        m = local_free.mean(axis=0)
        axis = m / np.linalg.norm(m)
    # snap onto a candidate axis (a symmetry or coordinate axis) when one is within SNAP_DEG and free
    cos = special @ axis
    k = int(np.argmax(cos))
    if cos[k] >= math.cos(math.radians(SNAP_DEG)) and not blocked(special[k][None], polys, tol)[0]:
        axis = special[k]
    # A's own symmetry axis, when the answer lies within SYMMETRY_SNAP_DEG of it and it is free but for the pieces'
    # approximation (three times the tolerance): a coaxial fit comes out along its axis
    on_symmetry = False
    for a in extra_axes:
        a = np.asarray(a, float) / np.linalg.norm(a)
        a = a if float(a @ axis) >= 0 else -a
        if float(a @ axis) >= math.cos(math.radians(SYMMETRY_SNAP_DEG)) and not blocked(a[None], polys, 3 * tol)[0]:
            axis, on_symmetry = a, True
            break
    if not on_symmetry and blocked(axis[None], polys, tol)[0]:
        # a mean of free directions that is not free itself: the nearest free one
        fd = dirs[free]
        axis = fd[int(np.argmax(fd @ axis))]
    travel = constrained_travel(axis, polys, reach, tol, length)
    n_free = int(free.sum())
    return Insertion(axis / np.linalg.norm(axis), travel, _clearance(axis, polys, tol), n_free, len(dirs))


def _length(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh) -> float:
    """How far A may have to travel to leave B: the pair's bounding-box diagonal [m]."""
    both = np.vstack([mesh_a.bounds, mesh_b.bounds])
    return float(np.linalg.norm(both.max(0) - both.min(0)))


def _clusters(dirs: np.ndarray, angle: float) -> list[np.ndarray]:
    """Groups of unit directions, joined where two lie within ``angle`` [rad] (connected components), largest first."""
    near = dirs @ dirs.T >= math.cos(angle)
    label = -np.ones(len(dirs), int)
    for i in range(len(dirs)):
        if label[i] >= 0:
            continue
        label[i] = i
        todo = [i]
        while todo:
            j = todo.pop()
            for k in np.flatnonzero(near[j] & (label < 0)):
                label[k] = i
                todo.append(k)
    groups = [dirs[label == g] for g in np.unique(label)]
    return sorted(groups, key=len, reverse=True)


def _choose(free: np.ndarray, polys: Sequence[_Polytope], slack: float, tol: float, length: float,
            mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh) -> np.ndarray:
    """The withdrawal among the free directions: group them into cones (clusters), take each cone's mean (or its
    nearest free member), and keep the cone along which A is hemmed in longest; between equals, the one that leads
    A away from B's centre (a through hole is left on A's own side)."""
    spacing = math.sqrt(4 * math.pi / N_SPHERE)
    best, best_key = None, None
    ahead = np.asarray(mesh_a.bounds.mean(axis=0) - mesh_b.bounds.mean(axis=0), float)
    for group in _clusters(free, 1.6 * spacing):
        m = group.mean(axis=0)
        rep = m / np.linalg.norm(m) if np.linalg.norm(m) > 1e-6 else group[0]
        if blocked(rep[None], polys, tol)[0]:
            rep = group[int(np.argmax(group @ rep))]
        travel = constrained_travel(rep, polys, slack, tol, length)
        key = (round(travel / max(slack, 1e-9), 1), float(rep @ ahead))
        if best_key is None or key > best_key:
            best, best_key = rep, key
    assert best is not None
    return best


def _clearance(axis: np.ndarray, polys: Sequence[_Polytope], tol: float) -> float:
    """The least sideways move [m] (16 directions perpendicular to ``axis``) before A meets B (inf: it never does)."""
    u = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    t = np.linspace(0, 2 * math.pi, 16, endpoint=False)
    side = np.cos(t)[:, None] * u + np.sin(t)[:, None] * v
    return float(first_contact(side, polys, tol).min())
