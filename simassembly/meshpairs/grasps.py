"""Antipodal grasps of the 2F-85 on A, found from A's mesh (docs/guides/own_objects.md, "Grasps").

For each TCP orientation (closing line y over a hemisphere of directions, approach z turned about it),
A's dense surface samples are binned on a grid in the TCP's (x, z) plane; per cell the extreme y of the
surface. Sliding windows over that grid give, at once for every TCP position, what the pads would meet:

* contact zone (the pads' face at the grasp's opening, :data:`~.gripper.CONTACT_HALF_X` across and
  :func:`~.gripper.contact_band` along the approach; one band per range of openings,
  :func:`~.gripper.opening_bands`, as the pads slide along the approach when the gripper opens): the part's
  extent across the closing line there is the grasp width, its middle the TCP;
* fingertip band (as far ahead as the fingertips reach at that opening, :func:`~.gripper.finger_reach`): the
  part must be no wider anywhere in it, so the pads close on the contact and nothing else;
* palm and base windows (behind the pads): empty.

Kept: widths within the stroke; contacts whose surface normals lie within the friction cone (a safety
factor :data:`CONE_SAFETY` on ``atan(friction)``; the mean normal and the median sample's, so a prism's edge
between two leaning faces is refused) and that are a line or a face on each pad, not a point
(:data:`MIN_PATCH`: a ball between flat pads turns about the closing line). Ranked by contact coverage,
closeness to A's centre of mass, the lever arm of the loads A meets in the hand about the closing line (:func:`torque_arms`: a parallel
jaw resists that torque by friction alone; grasps more than :data:`ARM_SLACK` worse than the best are left
out) and the contact normals' alignment; then spread out (no two within :data:`MIN_SEPARATION`).
:func:`grasp_clear` checks a grasp's gripper space against other geometry (B assembled, the table at a rest
pose, a stand), see ``gripper.py``. Lengths in metres.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy import ndimage
from scipy.spatial import cKDTree

from ..geometry import make_pose, transform_points
from . import gripper
from .insertion import fibonacci_sphere
from .surface import SurfaceSample, sample_surface

MIN_PATCH = 0.008  # [m] each pad's contact must be this long (a line or a face; a ball that fits the stroke gives < 6 mm, its facets up to 7)
CONE_SAFETY = 0.5  # a contact normal may lean at most this share of the friction cone's half-angle off the closing line
MIN_SEPARATION = (0.006, math.radians(20.0))  # [m], [rad]: two kept grasps differ by more than either
N_CLOSING, N_APPROACH = 32, 12
WIDTH_TOLERANCE = 0.0008  # [m] the part may be this much wider elsewhere in the finger band than at the contact
CLEARANCE_MARGIN = 0.002  # [m] the gripper's boxes grown by this for clearance checks
ARM_WEIGHT = 2.0  # score per unit of torque_arms / A's size: the windows that hold A nearest its loads are tried first
ARM_SLACK = 0.010  # [m] grasps whose torque arm exceeds the best grasp's by more than this are left out
_SAMPLES = 20000
_TRIED_PER_FRAME, _KEPT_PER_FRAME, _POOR_PER_FRAME = 16, 3, 4
_EDGE = 0.0015  # [m] a contact patch's centre stays this far inside the contact zone
# corners of gripper.envelope_corners(0.0) on a finger's inner face (y = 0 there): +1 / -1 as they move out to +-w/2
# (boxes 0 and 2 are the +y fingertip and finger, 1 and 3 the -y ones; 8 corners a box)
_CORNER_SIDE = np.where(np.isclose(gripper.envelope_corners(0.0)[:, 1], 0.0),
                        np.repeat([1.0, -1.0, 1.0, -1.0, 0.0, 0.0, 0.0], 8), 0.0)


@dataclass(frozen=True)
class GraspCandidate:
    """A grasp on A: ``T_a_tcp`` (4x4, A's frame), ``width`` [m], ``quality`` (higher is better), the worst
    contact normal's angle off the closing line ``cone`` [rad] and the lever arm about the closing line of the loads
    A meets in the hand ``arm`` [m] (:func:`torque_arms`)."""

    T_a_tcp: np.ndarray
    width: float
    quality: float
    cone: float
    arm: float = 0.0


def _window(arr: np.ndarray, axis: int, lo: int, hi: int, fn, fill: float) -> np.ndarray:
    """out[i] = fn(arr[i+lo : i+hi+1]) along ``axis`` (cells beyond the array count as ``fill``); ``fn`` is np.max,
    np.min or np.mean (scipy's running filters, O(n) whatever the window)."""
    n = arr.shape[axis]
    if hi < -(n - 1) or lo > n - 1:  # the window lies wholly beyond the array
        return np.full(arr.shape, fill)
    if (hi - lo) % 2:  # an odd window, centred on i + m (one cell wider than asked: the conservative side)
        hi += 1
    size, m = hi - lo + 1, (lo + hi) // 2
    filt = {np.max: ndimage.maximum_filter1d, np.min: ndimage.minimum_filter1d, np.mean: ndimage.uniform_filter1d}[fn]
    pad = [(0, 0)] * arr.ndim
    pad[axis] = (max(0, -m), max(0, m))
    centred = filt(np.pad(arr, pad, constant_values=fill), size, axis=axis, mode="constant", cval=fill)
    sl = [slice(None)] * arr.ndim
    sl[axis] = slice(max(0, -m) + m, max(0, -m) + m + n)
    return centred[tuple(sl)]


def _cell_extremes(cell: np.ndarray, y: np.ndarray, nx: int, nz: int) -> tuple[np.ndarray, np.ndarray]:
    """Per grid cell the largest and smallest ``y`` of the points in it (-inf / +inf where empty), (nx, nz) each."""
    order = np.argsort(cell, kind="stable")
    c, v = cell[order], y[order]
    starts = np.flatnonzero(np.r_[True, c[1:] != c[:-1]])
    ymax = np.full(nx * nz, -np.inf)
    ymin = np.full(nx * nz, np.inf)
    ymax[c[starts]] = np.maximum.reduceat(v, starts)
    ymin[c[starts]] = np.minimum.reduceat(v, starts)
    return ymax.reshape(nx, nz), ymin.reshape(nx, nz)


def _box_window(arr: np.ndarray, x: tuple[int, int], z: tuple[int, int], fn, fill: float) -> np.ndarray:
    return _window(_window(arr, 0, x[0], x[1], fn, fill), 1, z[0], z[1], fn, fill)


def _frames(closing: list[np.ndarray], approaches: list[np.ndarray]) -> list[np.ndarray]:
    """TCP orientations (3x3, columns x, y, z in A's frame): closing lines over a hemisphere plus ``closing``; for each,
    approaches turned about it in even steps plus the projections of ``approaches`` (so that a frame square to A's
    faces or pointing straight down at a rest pose is among them)."""
    ys = [y for y in fibonacci_sphere(2 * N_CLOSING) if y[2] > 0 or (y[2] == 0 and y[1] >= 0)]
    ys = _distinct([v / np.linalg.norm(v) for v in closing] + ys, math.radians(4.0), signless=True)
    out = []
    for y in ys:
        u = np.cross(y, [1.0, 0, 0] if abs(y[0]) < 0.9 else [0, 1.0, 0])
        u /= np.linalg.norm(u)
        v = np.cross(y, u)
        zs = []
        for a in approaches:
            p = np.asarray(a, float) - float(np.dot(a, y)) * y
            if np.linalg.norm(p) > 0.2:
                zs.append(p / np.linalg.norm(p))
        zs += [math.cos(t) * u + math.sin(t) * v for t in np.linspace(0, 2 * math.pi, N_APPROACH, endpoint=False)]
        for z in _distinct(zs, math.radians(8.0)):
            out.append(np.column_stack([np.cross(y, z), y, z]))
    return out


def _distinct(vs: list[np.ndarray], angle: float, signless: bool = False) -> list[np.ndarray]:
    """``vs`` without the ones within ``angle`` [rad] of an earlier one (of either sign when ``signless``)."""
    out: list[np.ndarray] = []
    c = math.cos(angle)
    for v in vs:
        if all((abs(float(v @ o)) if signless else float(v @ o)) < c for o in out):
            out.append(v)
    return out


def special_directions(mesh: trimesh.Trimesh, n_faces: int = 8) -> list[np.ndarray]:
    """Directions a good grasp is often square to: the mesh's coordinate axes, its principal axes and the normals of its
    largest flat regions."""
    props = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    _, principal = np.linalg.eigh(props.moment_inertia)
    normals = np.asarray(mesh.face_normals, float)
    areas = np.asarray(mesh.area_faces, float)
    keys = np.round(normals * 20).astype(int)  # ~3 degree bins
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    area_per = np.bincount(inverse.ravel(), weights=areas)
    flats = []
    for k in np.argsort(-area_per)[:n_faces]:
        m = normals[inverse.ravel() == k].mean(axis=0)
        flats.append(m / np.linalg.norm(m))
    return [*np.eye(3), *principal.T, *flats]


@dataclass(frozen=True)
class Plane:
    """A half-space the gripper must stay in, in A's frame: ``normal . x >= offset`` (the table under A at a rest
    pose, the table or the wall beside B when assembled)."""

    normal: np.ndarray
    offset: float

    @staticmethod
    def table(T_support_a: np.ndarray, height: float = 0.0) -> Plane:
        """The half-space above ``z = height`` of the support frame, in A's frame (A placed by ``T_support_a``)."""
        n = T_support_a[:3, :3].T @ np.array([0.0, 0.0, 1.0])
        return Plane(n, float(height - T_support_a[2, 3]))


def torque_arms(T_a_tcp: np.ndarray, com: np.ndarray, loads: Sequence[np.ndarray]) -> np.ndarray:
    """For TCP poses (N,4,4 or 4,4; A's frame), the largest lever arm [m] about the closing line of a force through A's
    centre of mass ``com`` along any of ``loads`` (unit directions, A's frame): the torque the pads must hold by
    friction alone, per unit of that force. (N,) zeros without loads."""
    T = np.asarray(T_a_tcp, float).reshape(-1, 4, 4)
    arms = np.zeros(len(T))
    r = np.asarray(com, float)[None] - T[:, :3, 3]
    for d in loads:
        u = np.cross(T[:, :3, 1], np.asarray(d, float)[None])
        n = np.linalg.norm(u, axis=1)
        arms = np.maximum(arms, np.where(n > 1e-9, np.abs(np.einsum("ij,ij->i", r, u)) / np.maximum(n, 1e-9), 0.0))
    return arms


@dataclass(frozen=True)
class _Cells:
    """The gripper's parts in grid cells of side ``h`` [m], in the TCP's (x, z) plane: half-widths across the closing
    line and (z0, z1) spans along the approach."""

    h: float  # [m]
    contact_x: int  # the pads' contact half-width
    tip_x: int  # the fingertips' half-width
    palm_x: int
    palm_z: tuple[int, int]
    base_x: int
    base_z: tuple[int, int]
    # per range of openings: (w0 [m], w1 [m], contact band (z0, z1), fingertip sweep (z0, z1), envelope corners at
    # zero width [m]); the fingers swing on an arc, so both move with the opening
    bands: tuple[tuple[float, float, tuple[int, int], tuple[int, int], np.ndarray], ...]

    @staticmethod
    def of(h: float) -> _Cells:
        """The gripper on a grid of cell side ``h`` [m]."""
        bands = []
        for w0, w1 in gripper.opening_bands():
            z0, z1 = gripper.contact_band(w0, w1)
            reach = gripper.finger_reach(w0)
            bands.append((w0, w1, (int(math.ceil(z0 / h)), int(math.floor(z1 / h))),
                          (int(math.floor(gripper.TIP_Z0 / h)), int(math.ceil(reach / h))), gripper.envelope_corners(0.0, reach)))
        return _Cells(h, int(round(gripper.CONTACT_HALF_X / h)), int(math.ceil(gripper.TIP_HALF_X / h)),
                      int(math.ceil(gripper.PALM_HALF_X / h)),
                      (int(math.floor(gripper.PALM_Z[0] / h)), int(math.floor(gripper.PALM_Z[1] / h))),
                      int(math.ceil(gripper.BASE_HALF / h)),
                      (int(math.floor(gripper.WRIST_Z[0] / h)), int(math.floor(gripper.BASE_Z[1] / h))), tuple(bands))

    @property
    def ahead(self) -> int:
        """[cells] the contact bands' furthest reach ahead of the TCP."""
        return max(b[2][1] for b in self.bands)


def _search_directions(mesh: trimesh.Trimesh, extra_closing: Sequence[np.ndarray] | None,
                       approach_within: tuple[np.ndarray, float] | None) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(closing lines, approaches) to try besides the hemisphere's, unit vectors in A's frame: A's special directions
    (both ways for an approach), the given closing lines and, with ``approach_within``, its direction and the
    closing lines square to both it and one of A's directions."""
    special = special_directions(mesh)
    approaches = [*special, *(-d for d in special)]
    closing = [*special, *(extra_closing or [])]
    if approach_within is not None:
        d = np.asarray(approach_within[0], float)
        approaches.append(d)
        closing += [c / np.linalg.norm(c) for c in (np.cross(v, d) for v in special) if np.linalg.norm(c) > 0.2]
    return closing, approaches


def _windows_in_frame(q: np.ndarray, cells: _Cells):
    """The TCP windows of one orientation where the pads close on A: ``q`` is A's samples in the TCP's axes (N, 3)
    [m]. Returns (grid origin lo (3,) [m], cell i, cell k, width [m], y centre [m], contact cover, band), each of the
    last six one entry per window, or None when there is none."""
    h = cells.h
    lo = q.min(axis=0)
    lo[2] -= cells.ahead * h  # TCP positions short of A along the approach too: the pads reach past the TCP onto it
    ix = ((q[:, 0] - lo[0]) / h).astype(int)
    iz = ((q[:, 2] - lo[2]) / h).astype(int)
    nx, nz = ix.max() + 1, iz.max() + 1
    ymax, ymin = _cell_extremes(ix * nz + iz, q[:, 1], nx, nz)
    occupied = np.isfinite(ymax).astype(float)
    palm = np.maximum(_box_window(occupied, (-cells.palm_x, cells.palm_x), cells.palm_z, np.max, 0.0),
                      _box_window(occupied, (-cells.base_x, cells.base_x), cells.base_z, np.max, 0.0)) == 0
    if not palm.any():
        return None
    # across the closing line first (shared by every band), then along the approach per band
    cx, tx = cells.contact_x, cells.tip_x
    x_hi, x_lo = _window(ymax, 0, -cx, cx, np.max, -np.inf), _window(ymin, 0, -cx, cx, np.min, np.inf)
    x_cover = _window(occupied, 0, -cx, cx, np.mean, 0.0)
    t_hi, t_lo = _window(ymax, 0, -tx, tx, np.max, -np.inf), _window(ymin, 0, -tx, tx, np.min, np.inf)
    found = []  # per band: (cell i, cell k, width, y centre, cover, band)
    for b, (w0, w1, (cz0, cz1), fz, _) in enumerate(cells.bands):
        c_hi = _window(x_hi, 1, cz0, cz1, np.max, -np.inf)
        c_lo = _window(x_lo, 1, cz0, cz1, np.min, np.inf)
        with np.errstate(invalid="ignore"):
            width = c_hi - c_lo
            ok = palm & np.isfinite(width) & (width >= max(w0, gripper.MIN_GRASP_WIDTH)) & (width <= w1)
        if not ok.any():
            continue
        # the part is no wider anywhere the fingertips sweep than at the contact (so the pads close on it)
        ok &= (_window(t_hi, 1, fz[0], fz[1], np.max, -np.inf) <= c_hi + WIDTH_TOLERANCE)
        ok &= (_window(t_lo, 1, fz[0], fz[1], np.min, np.inf) >= c_lo - WIDTH_TOLERANCE)
        if not ok.any():
            continue
        ii, kk = np.nonzero(ok)
        cover = _window(x_cover, 1, cz0, cz1, np.mean, 0.0)[ii, kk]
        found.append((ii, kk, width[ii, kk], 0.5 * (c_hi[ii, kk] + c_lo[ii, kk]), cover, np.full(len(ii), b)))
    if not found:
        return None
    return (lo, *(np.concatenate(a) for a in zip(*found, strict=True)))


def _clear_of_planes(R: np.ndarray, origin: np.ndarray, widths: np.ndarray, band: np.ndarray, cells: _Cells,
                     planes: Sequence[Plane]) -> np.ndarray:
    """(N,) bool: the whole gripper of each window (TCP ``origin`` (N, 3) [m] in A's frame, opening ``widths`` [m])
    stays in every half-space of ``planes`` by :data:`CLEARANCE_MARGIN`."""
    keep = np.ones(len(origin), bool)
    for plane in planes:  # the gripper's lowest corner over each plane, per window (corners move with the width)
        base = np.stack([(c @ R.T) @ plane.normal for *_, c in cells.bands])[band]  # (N, 56) at zero width, the band's reach
        shift = _CORNER_SIDE * float(R[:, 1] @ plane.normal)  # d/d(w/2) of each corner's height
        low = (base + 0.5 * widths[:, None] * shift[None]).min(axis=1)
        keep &= origin @ plane.normal + low >= plane.offset + CLEARANCE_MARGIN
    return keep


def _tried_first(origin: np.ndarray, score: np.ndarray, size: float) -> np.ndarray:
    """Indices of the windows to try, at most :data:`_TRIED_PER_FRAME`: the best window of each region of A first (a
    stem as well as a head), then the next best of each."""
    region = np.floor(origin / (size / 6.0)).astype(int)
    order = np.argsort(-score)
    _, first = np.unique(region[order], axis=0, return_index=True)
    lead = order[np.sort(first)]
    return np.concatenate([lead, order[~np.isin(order, lead)]])[:_TRIED_PER_FRAME]


def _grasps_in_frame(R: np.ndarray, s: SurfaceSample, tree: cKDTree, cells: _Cells, size: float, com: np.ndarray,
                     cone_max: float, obs: np.ndarray | None, planes: Sequence[Plane],
                     loads: Sequence[np.ndarray]) -> list[GraspCandidate]:
    """Up to :data:`_KEPT_PER_FRAME` grasps of the TCP orientation ``R`` (columns: x, closing line y, approach z in
    A's frame), best scored first; ``cone_max`` [rad] the contact normals' largest lean off the closing line."""
    h = cells.h
    windows = _windows_in_frame(s.points @ R, cells)  # (x, y, z) of every sample in this orientation
    if windows is None:
        return []
    lo, ii, kk, widths, yc, cover, band = windows
    centre = np.stack([lo[0] + (ii + 0.5) * h, yc, lo[2] + (kk + 0.5) * h], 1)
    origin = centre @ R.T  # TCP positions in A's frame
    keep = _clear_of_planes(R, origin, widths, band, cells, planes)
    if not keep.any():
        return []
    widths, origin, cover = widths[keep], origin[keep], cover[keep]
    Ts = np.repeat(make_pose(R)[None], len(origin), 0)
    Ts[:, :3, 3] = origin
    arms = torque_arms(Ts, com, loads)
    score = cover - 0.5 * np.linalg.norm(origin - com, axis=1) / size - ARM_WEIGHT * arms / size
    out: list[GraspCandidate] = []
    poor = 0
    for j in _tried_first(origin, score, size):
        w = float(widths[j])
        if obs is not None and gripper.points_in_envelope((obs - origin[j]) @ R, w, CLEARANCE_MARGIN).any():
            continue
        cone, patch = contact_quality(s, Ts[j], w, tree=tree)
        if cone > cone_max or patch < MIN_PATCH:
            poor += 1
            if poor >= _POOR_PER_FRAME and not out:  # this orientation meets A badly everywhere (a ball): the next
                break
            continue
        out.append(GraspCandidate(Ts[j], w, float(score[j]) - cone / math.pi + min(patch, 0.012) / 0.012, cone, float(arms[j])))
        if len(out) >= _KEPT_PER_FRAME:
            break
    return out


def antipodal_grasps(mesh: trimesh.Trimesh, com: np.ndarray, friction: float = 0.8, max_grasps: int = 60,
                     obstacles: np.ndarray | None = None, planes: Sequence[Plane] = (), approach_within: tuple[np.ndarray, float] | None = None,
                     extra_closing: list[np.ndarray] | None = None, seed: int = 0,
                     sample: SurfaceSample | None = None, loads: Sequence[np.ndarray] = ()) -> list[GraspCandidate]:
    """Up to ``max_grasps`` spread-out antipodal grasps on the closed ``mesh`` (A's frame), best first.

    ``obstacles``: points (A's frame [m]; B assembled and swept along the insertion) that must lie outside the
    gripper's space; ``planes``: half-spaces the whole gripper must stay in, by :data:`CLEARANCE_MARGIN`;
    ``approach_within``: (a unit direction d in A's frame, cos c): only approaches z with z . d >= c (e.g. within 60
    degrees of straight down at a rest pose); ``loads``: directions (A's frame) of the forces A meets in the hand (the
    insertion, gravity): grasps whose closing line passes more than :data:`ARM_SLACK` further from their line through
    the centre of mass than the best grasp's are left out (:func:`torque_arms`).
    """
    s = sample or sample_surface(mesh, _SAMPLES, seed)
    size = float((mesh.bounds[1] - mesh.bounds[0]).max())
    cells = _Cells.of(max(0.001, size / 120.0))  # grid cell [m]: A's size over 120, at least 1 mm
    cone_max = CONE_SAFETY * math.atan(friction)
    obs = None if obstacles is None or not len(obstacles) else np.asarray(obstacles, float)
    tree = cKDTree(s.points)
    closing, approaches = _search_directions(mesh, extra_closing, approach_within)
    pool: list[GraspCandidate] = []
    for R in _frames(closing, approaches):
        if approach_within is not None and float(R[:, 2] @ approach_within[0]) < approach_within[1]:
            continue
        pool += _grasps_in_frame(R, s, tree, cells, size, com, cone_max, obs, planes, loads)
    return _spread(keep_levered(pool, com, loads), size, max_grasps)


def keep_levered(grasps: Sequence[GraspCandidate], com: np.ndarray, loads: Sequence[np.ndarray]) -> list[GraspCandidate]:
    """``grasps`` (in order) whose :func:`torque_arms` for ``loads`` is at most :data:`ARM_SLACK` more than the best one's,
    their ``arm`` set to it; all of them without loads."""
    if not grasps or not loads:
        return list(grasps)
    arms = torque_arms(np.stack([g.T_a_tcp for g in grasps]), com, loads)
    return [dataclasses.replace(g, arm=float(a)) for g, a in zip(grasps, arms, strict=True) if a <= arms.min() + ARM_SLACK]


def _spread(pool: list[GraspCandidate], size: float, max_grasps: int) -> list[GraspCandidate]:
    """Up to ``max_grasps`` of ``pool``, no two alike (MIN_SEPARATION), taken in turn from regions of A (cells of a
    sixth of its size) so that every graspable region is represented, best first within each."""
    pool = sorted(pool, key=lambda g: -g.quality)
    cell = size / 6.0
    regions: dict[tuple[int, ...], list[GraspCandidate]] = {}
    for g in pool:
        regions.setdefault(tuple(np.floor(g.T_a_tcp[:3, 3] / cell).astype(int)), []).append(g)
    queues = sorted(regions.values(), key=lambda q: -q[0].quality)
    out: list[GraspCandidate] = []
    while len(out) < max_grasps and any(queues):
        for q in queues:
            while q:
                g = q.pop(0)
                if not any(np.linalg.norm(g.T_a_tcp[:3, 3] - o.T_a_tcp[:3, 3]) < MIN_SEPARATION[0]
                           and _angle(g.T_a_tcp[:3, :3], o.T_a_tcp[:3, :3]) < MIN_SEPARATION[1] for o in out):
                    out.append(g)
                    break
            if len(out) >= max_grasps:
                break
    return sorted(out, key=lambda g: -g.quality)


def _angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle [rad] between two TCP orientations, a parallel jaw's 180-degree turn about z counted as the same."""
    best = math.pi
    for flip in (np.eye(3), np.diag([-1.0, -1.0, 1.0])):
        c = (np.trace(Ra.T @ Rb @ flip) - 1.0) / 2.0
        best = min(best, math.acos(max(-1.0, min(1.0, c))))
    return best


def contact_quality(sample: SurfaceSample, T_a_tcp: np.ndarray, width: float, band: float = 0.0001,
                    tree: cKDTree | None = None) -> tuple[float, float]:
    """How well the pads hold at a grasp: (the larger, over the two pads, of the angle [rad] between the contact
    normal and the closing line, the smaller extent [m] of the two contact patches). A pad's contact is the surface
    within ``band`` of the part's extreme on the pad's face (:func:`~.gripper.contact_band` at this ``width``); its
    angle is the larger of its mean normal's and its samples' median angle, so an edge between two faces that both
    lean off the closing line (a prism held across its corners) counts as leaning, though their mean lies along it.
    A patch of a point (a sphere between flat pads) lets the part turn about the closing line; (pi, 0) when a side
    has no contact."""
    R, t = T_a_tcp[:3, :3], T_a_tcp[:3, 3]
    z0, z1 = gripper.contact_band(width)
    # the contacts lie on the pads' faces at about +-width/2 across (the width is the zone's extent there)
    reach = math.hypot(gripper.CONTACT_HALF_X, max(abs(z0), abs(z1))) + 0.003
    ends = t + np.outer([0.5 * width, -0.5 * width], R[:, 1])
    if tree is None:
        near = np.flatnonzero(np.linalg.norm(sample.points[:, None] - ends[None], axis=2).min(axis=1) <= reach)
    else:
        near = np.unique(np.concatenate([np.asarray(tree.query_ball_point(e, reach), int) for e in ends]))
    q = (sample.points[near] - t) @ R
    n = sample.normals[near] @ R
    zone = (np.abs(q[:, 0]) <= gripper.CONTACT_HALF_X) & (q[:, 2] >= z0) & (q[:, 2] <= z1)
    if not zone.any():
        return math.pi, 0.0
    worst, patch = 0.0, math.inf
    for sign in (1.0, -1.0):
        side = zone & (sign * q[:, 1] >= sign * (q[zone, 1].max() if sign > 0 else q[zone, 1].min()) - band)
        if not side.any():
            return math.pi, 0.0
        along = np.clip(sign * n[side][:, 1], -1.0, 1.0)  # each sample normal's cosine to the closing line
        m = n[side].mean(axis=0)
        m /= max(np.linalg.norm(m), 1e-12)
        worst = max(worst, math.acos(max(-1.0, min(1.0, sign * float(m[1])))), math.acos(float(np.median(along))))
        xz = q[side][:, [0, 2]]
        cx, cz = xz.mean(axis=0)
        if abs(cx) > gripper.CONTACT_HALF_X - _EDGE or not z0 + _EDGE <= cz <= z1 - _EDGE:
            return math.pi, 0.0  # the part is widest at the zone's edge: it touches the pad further out, not here
        # the patch's length: 4 standard deviations along its main direction (a segment's length, a disc's diameter)
        spread = float(np.linalg.eigvalsh(np.cov(xz.T)).max()) if len(xz) > 2 else 0.0
        patch = min(patch, 4.0 * math.sqrt(max(spread, 0.0)))
    return worst, patch


def grasp_clear(points_a: np.ndarray, T_a_tcp: np.ndarray, width: float, margin: float = CLEARANCE_MARGIN) -> bool:
    """True when no point (A's frame [m]: of B assembled, of a stand, of the table) lies in the gripper's space
    around the grasp (``gripper.envelope_boxes`` grown by ``margin``)."""
    if not len(points_a):
        return True
    q = transform_points(np.linalg.inv(T_a_tcp), np.asarray(points_a, float))
    return not gripper.points_in_envelope(q, width, margin).any()
