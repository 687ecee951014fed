"""How A starts a trial: on the table in a stable pose that leaves a grasp reachable, or on a stand made for it.

Rest poses come from ``trimesh.poses.compute_stable_poses`` (quasi-static toppling from random
orientations, probability-ranked), merged when A's symmetry makes two the same, and kept when

* their probability is at least :data:`MIN_PROBABILITY` and A must tilt at least :data:`MIN_TIP_DEG`
  before it topples (its centre of mass stays over the support polygon), and
* some grasp that also places A approaches within 60 degrees of straight down (``PlannerConfig.min_down_cos``)
  with the whole gripper clear of the table.

Each pose takes the grasps of the steepest tier of :data:`PICK_TIERS` (within 10, 30 or 60 degrees of
down) that has any: a pick from straight above forgives a pose estimate most, and the planner, which also
weighs the place, would otherwise prefer a tilted one. Grasps are kept by their lever about the closing
line (``grasps.keep_levered``) for the loads of the insertion, of gravity at the place and of gravity at
that pose (A hangs from the pads as it is lifted).

The pose nearest to how A sits assembled comes first (the least turn in the hand); poses needing more than
:data:`REORIENT_SLACK_DEG` more turning are left out, so a trial's difficulty does not hang on its seed.

When none is kept, A starts on a **stand** (a static prop, as the bread's rack): :func:`build_stand` lifts
A, in the first orientation that admits a grasp of the steepest tier, just high enough that the gripper,
:data:`POSE_ALLOWANCE` further along its approach, clears the table, and fills the space under it with a
cradle: columns up to a pocket shaped like A's underside (offset by :data:`STAND_CLEARANCE`), to at most
:data:`MAX_POCKET_DEPTH` above A's lowest point, with the gripper's space around the chosen grasp (and its
symmetric variants within 30 degrees of down, :data:`CARVE_COS`), grown by :data:`POSE_ALLOWANCE` across and
along the approach, cut away: a pose estimate that far off still picks A without meeting the stand. Where
no cradle with that room holds A, the stand is made without it. The columns are the stand's exact convex
pieces (boxes). Orientations tried: A's stable poses, A as it sits assembled, and A turned so that a grasp
it can be placed with points straight down. Lengths in metres.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError

from ..errors import ConfigError
from ..families.base import Part, RestPose
from ..geometry import Symmetry, axis_angle_to_matrix, make_pose, transform_points
from . import gripper
from .grasps import GraspCandidate, Plane, antipodal_grasps, keep_levered
from .surface import SurfaceSample, sample_surface

MIN_PROBABILITY = 0.02
MIN_TIP_DEG = 15.0  # A must tilt this far before it topples (or rolls) from a rest pose
MIN_DOWN_COS = 0.5  # a pick approach within 60 degrees of straight down (PlannerConfig.min_down_cos)
VERTICAL_COS = math.cos(math.radians(10.0))  # a pick from straight above: within 10 degrees of down
STAND_DOWN_COS = math.cos(math.radians(30.0))  # the grasp a stand is made for approaches within 30 degrees of down
CARVE_COS = math.cos(math.radians(30.0))  # a stand leaves room for that grasp's symmetric variants within 30 degrees of down
TABLE_MARGIN = 0.003  # [m] the gripper's space stays this far above the table
STAND_FLOOR = 0.008  # [m] least stand material under A
STAND_CLEARANCE = 0.0015  # [m] A's underside to the pocket, and its sides to the pocket walls
MAX_POCKET_DEPTH = 0.025  # [m] pocket walls at most this far above A's lowest point
MAX_COM_OVER_POCKET = 2.5  # A's centre of mass at most this many pocket depths above its lowest point on a stand
MAX_LIFT = 0.10  # [m] highest A is lifted on a stand
RIM_WIDTH = 0.012  # [m] stand material around A's footprint
CARVE_MARGIN = 0.004  # [m] stand surface below the gripper's space
POSE_ALLOWANCE = 0.015  # [m] a stand leaves the gripper this much more room round its grasp and along its approach (a pose 15 mm off)
STAND_MASS = 1.0  # [kg] (a static prop: the value only satisfies check_pair)
MAX_STAND_PIECES = 600
COLUMN_STEP = 0.001  # [m] stand column heights are floored to this (fewer, larger columns)
SYMMETRY_SAMPLES = 16  # PlannerConfig.symmetry_samples
MAX_REST_POSES = 3
REORIENT_SLACK_DEG = 20.0  # rest poses that need this much more turning than the best one are left out
# a rest pose or stand takes the grasps of the first tier (cosine of the pick approach to straight down) that has any:
# a pick from straight above forgives a pose estimate most (the fingers' opening across, the pads' length along), and
# the planner, which also weighs the place, would otherwise prefer a tilted one
PICK_TIERS = (VERTICAL_COS, STAND_DOWN_COS, MIN_DOWN_COS)
_LIFT_SPARE = 0.0005  # [m] a stand lifts A this much more than the gripper needs (no tie at the margin)
_CARVE_STEP = 0.003  # [m] lattice spacing of the gripper's space when it is cut out of a stand (CARVE_MARGIN covers it)


@dataclass(frozen=True)
class StablePose:
    """``T_support_a`` puts A on the table (z = 0) with its centre of mass over the support origin;
    ``probability`` (merged over symmetric equivalents) and ``tip`` [rad]: how far A tilts before it topples."""

    T_support_a: np.ndarray
    probability: float
    tip: float


def tipping_angle(mesh: trimesh.Trimesh, T_support_a: np.ndarray, com: np.ndarray, contact: float = 0.001) -> float:
    """How far [rad] A, placed by ``T_support_a`` on z = 0, tilts about the nearest edge of its support polygon (the
    hull of its points within ``contact`` of the table) before its centre of mass passes over it; <= 0 if unstable."""
    v = transform_points(T_support_a, np.asarray(mesh.vertices, float))
    c = transform_points(T_support_a, np.asarray(com, float)[None])[0]
    foot = v[v[:, 2] <= v[:, 2].min() + contact][:, :2]
    if len(foot) < 3:
        return 0.0
    try:
        hull = ConvexHull(foot)
    except QhullError:  # collinear contacts: a line support
        return 0.0
    # signed distance of the COM's projection inside the polygon: min over edges of -(n . p + d)
    margin = float(-(hull.equations[:, :2] @ c[:2] + hull.equations[:, 2]).max())
    return math.atan2(margin, max(c[2] - v[:, 2].min(), 1e-9))


def stable_poses(mesh: trimesh.Trimesh, com: np.ndarray, symmetry: Symmetry) -> list[StablePose]:
    """A's stable poses on the table, most probable first, one per class of symmetric equivalents."""
    transforms, probs = trimesh.poses.compute_stable_poses(mesh, center_mass=com)
    merged: list[tuple[np.ndarray, float, np.ndarray]] = []  # (T, probability, A's up direction)
    for T, p in zip(transforms, probs, strict=True):
        up = T[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # the direction in A's frame that points up
        for i, (_, q, u) in enumerate(merged):
            if _same_up(up, u, symmetry):
                merged[i] = (merged[i][0], q + float(p), u)
                break
        else:
            merged.append((np.asarray(T, float), float(p), up))
    out = []
    for T, p, _ in sorted(merged, key=lambda m: -m[1]):
        c = transform_points(T, np.asarray(com, float)[None])[0]
        T = make_pose(translation=[-c[0], -c[1], 0.0]) @ T  # centre of mass over the support origin
        out.append(StablePose(T, p, tipping_angle(mesh, T, com)))
    return out


def _same_up(u: np.ndarray, v: np.ndarray, symmetry: Symmetry, tol: float = 0.05) -> bool:
    """Whether two rest poses with A's directions ``u``, ``v`` pointing up differ only by a yaw and A's symmetry."""
    for S in symmetry.discrete:
        w = S @ u
        if symmetry.continuous_axis is not None:  # any turn about the axis: compare the angle to it
            a = np.asarray(symmetry.continuous_axis, float)
            if abs(float(w @ a) - float(v @ a)) < tol:
                return True
        elif float(np.linalg.norm(w - v)) < tol:
            return True
    return False


def reorientation(T_support_a: np.ndarray, symmetry: Symmetry) -> float:
    """The angle [rad] between A's up at a rest pose and its up when assembled (canonical +z), modulo A's symmetry."""
    up = T_support_a[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    z = np.array([0.0, 0.0, 1.0])
    best = math.pi
    for S in symmetry.discrete:
        w = S @ up
        if symmetry.continuous_axis is not None:  # a turn about the axis keeps w's angle to it: compare those angles
            a = np.asarray(symmetry.continuous_axis, float)
            best = min(best, abs(math.acos(max(-1.0, min(1.0, float(w @ a)))) - math.acos(max(-1.0, min(1.0, float(z @ a))))))
        else:
            best = min(best, math.acos(max(-1.0, min(1.0, float(w @ z)))))
    return best


def grasp_variants(grasps: Sequence[GraspCandidate], symmetry: Symmetry, T_support_a: np.ndarray | None = None
                   ) -> list[tuple[int, np.ndarray]]:
    """(index into ``grasps``, T_a_tcp) for each grasp times A's symmetry elements times the jaw's half turn, and, with a
    continuous axis and A placed by ``T_support_a``, each grasp turned about the axis to approach most steeply down:
    the candidates the planner makes (``control/planner.py``: ``grasp_candidates``, ``_most_downward``)."""
    flip = make_pose(np.diag([-1.0, -1.0, 1.0]))
    out = []
    for i, g in enumerate(grasps):
        for S in symmetry.elements(SYMMETRY_SAMPLES):
            base = make_pose(S) @ g.T_a_tcp
            out += [(i, base), (i, base @ flip)]
        if symmetry.continuous_axis is not None and T_support_a is not None:
            a = np.asarray(symmetry.continuous_axis, float)
            z = g.T_a_tcp[:3, 2]
            z_perp = z - (a @ z) * a
            R = T_support_a[:3, :3]
            down = np.array([0.0, 0.0, -1.0])
            turn = math.atan2(float((R @ np.cross(a, z_perp)) @ down), float((R @ z_perp) @ down))
            base = make_pose(axis_angle_to_matrix(a, turn)) @ g.T_a_tcp
            out += [(i, base), (i, base @ flip)]
    return out


def reachable(grasps: Sequence[GraspCandidate], T_support_a: np.ndarray, symmetry: Symmetry, min_down_cos: float = MIN_DOWN_COS,
              obstacles_support: np.ndarray | None = None) -> list[int]:
    """Indices of the grasps of which some symmetric variant, with A at ``T_support_a``, approaches within
    acos(``min_down_cos``) of straight down with the gripper above the table and clear of ``obstacles_support``
    (points in the support frame, e.g. a stand's surface)."""
    down = np.array([0.0, 0.0, -1.0])
    corners = gripper.envelope_corners
    ok: set[int] = set()
    for i, T_a_tcp in grasp_variants(grasps, symmetry, T_support_a):
        if i in ok:
            continue
        T = T_support_a @ T_a_tcp
        if float(T[:3, 2] @ down) < min_down_cos:
            continue
        w = grasps[i].width
        if transform_points(T, corners(w))[:, 2].min() < TABLE_MARGIN:
            continue
        if obstacles_support is not None and len(obstacles_support):
            q = transform_points(np.linalg.inv(T), obstacles_support)
            if gripper.points_in_envelope(q, w, 0.001).any():
                continue
        ok.add(i)
    return sorted(ok)


@dataclass(frozen=True)
class Stand:
    """A stand made for A: ``part`` (its mesh and box pieces in the support frame), A's pose on it, and the grasps
    (indices) it leaves reachable."""

    part: Part
    T_support_a: np.ndarray
    grasp_indices: tuple[int, ...]


def _lift_needed(T0: np.ndarray, T_a_tcp: np.ndarray, width: float, allowance: float = 0.0) -> float:
    """How far A placed by ``T0`` (on z = 0) must rise for the gripper at this grasp, come ``allowance`` [m] further
    along its approach, to clear the table and a stand floor."""
    T = T0 @ T_a_tcp @ make_pose(translation=[0.0, 0.0, allowance])
    low = float(transform_points(T, gripper.envelope_corners(width))[:, 2].min())
    return max(STAND_FLOOR, TABLE_MARGIN + _LIFT_SPARE - low)


def build_stand(mesh: trimesh.Trimesh, com: np.ndarray, grasps: Sequence[GraspCandidate], symmetry: Symmetry,
                T0: np.ndarray, seed: int = 0, max_tries: int = 12, down_cos: float = STAND_DOWN_COS,
                allowance: float = 0.0) -> Stand | None:
    """A stand for A placed by ``T0`` (on z = 0), made for one of ``grasps`` (within acos(``down_cos``) of down): A lifted by
    the least height at which that grasp clears the table (at most :data:`MAX_LIFT`) and a cradle under it, the gripper's
    space around the grasp's symmetric variants cut away (see the module docstring), both with ``allowance`` [m] of room
    for a pose estimate that is off. Grasps are tried by least lift, then quality, until the cradle that is left holds A
    (at most ``max_tries``); None when none does."""
    down = np.array([0.0, 0.0, -1.0])
    variants = grasp_variants(grasps, symmetry, T0)  # (a lift changes no approach: the same variants hold after it)
    lifts: dict[int, float] = {}
    for i, T_a_tcp in variants:
        if float((T0 @ T_a_tcp)[:3, 2] @ down) < down_cos:
            continue
        lift = _lift_needed(T0, T_a_tcp, grasps[i].width, allowance)
        if lift <= MAX_LIFT:
            lifts[i] = min(lift, lifts.get(i, math.inf))
    order = sorted(lifts, key=lambda i: (round(lifts[i], 3), -grasps[i].quality))
    for chosen in order[:max_tries]:
        T = make_pose(translation=[0.0, 0.0, lifts[chosen]]) @ T0
        # the gripper's space of the grasp's symmetric variants within CARVE_VARIANTS_DEG of straight down: the planner
        # prefers a vertical pick; a cradle carved for every variant it could take (60 degrees) would not hold A
        mine = [(Tv, float((T @ Tv)[:3, 2] @ down)) for i, Tv in variants if i == chosen]
        steepest = max(c for _, c in mine)  # a grasp tilted along A's axis has no variant within 30 degrees: its best
        carve = [(Tv, grasps[chosen].width) for Tv, c in mine if c >= min(CARVE_COS, steepest - 0.02)]
        part = _cradle(mesh, com, T, carve, seed, allowance)
        if part is None:
            continue
        surface = sample_surface(part.mesh, 20000, seed).points
        keep = reachable(grasps, T, symmetry, obstacles_support=surface)
        if chosen in keep:
            return Stand(part, T, tuple(keep))
    return None


@dataclass(frozen=True)
class Start:
    """How A starts: its rest poses (a stand in at most one), the grasps usable at them (A's frame), and notes."""

    rest_poses: tuple[RestPose, ...]
    grasps: tuple[GraspCandidate, ...]
    notes: tuple[str, ...]


def as_assembled(mesh: trimesh.Trimesh) -> np.ndarray:
    """``T_support_a`` of A standing as it sits assembled: lowest point on z = 0, its bounding box centred over the origin."""
    lo, hi = mesh.bounds
    return make_pose(translation=[-0.5 * (lo[0] + hi[0]), -0.5 * (lo[1] + hi[1]), -lo[2]])


def grasp_down(mesh: trimesh.Trimesh, T_a_tcp: np.ndarray) -> np.ndarray:
    """``T_support_a`` that turns A so that the grasp ``T_a_tcp`` approaches straight down, closing along the support's x,
    A's lowest point on z = 0 and its bounding box centred over the origin."""
    R = np.column_stack([T_a_tcp[:3, 1], np.cross(-T_a_tcp[:3, 2], T_a_tcp[:3, 1]), -T_a_tcp[:3, 2]]).T  # A's axes -> support
    v = np.asarray(mesh.vertices, float) @ R.T
    lo, hi = v.min(axis=0), v.max(axis=0)
    return make_pose(R, [-0.5 * (lo[0] + hi[0]), -0.5 * (lo[1] + hi[1]), -lo[2]])


def choose_start(mesh: trimesh.Trimesh, com: np.ndarray, symmetry: Symmetry, friction: float, obstacles: np.ndarray,
                 planes: Sequence[Plane], force_stand: bool = False, seed: int = 0, sample: SurfaceSample | None = None,
                 max_rest_poses: int = MAX_REST_POSES, grasps_per_pose: int = 12, loads: Sequence[np.ndarray] = ()) -> Start:
    """A's rest poses and grasps (see the module docstring). ``obstacles``/``planes``: what every grasp must clear at
    the place (B assembled and swept, the table or wall beside it), and ``loads``: the directions of the forces A meets
    in the hand, as :func:`~.grasps.antipodal_grasps` takes them. ``force_stand``: start on a stand even when a table
    pose would do. ConfigError when A cannot be started at all.

    In order: the table with a pick within 30 degrees of down, a stand with one, the table with a pick within 60
    degrees, a stand with one. A low part picked steeply from a stand is surer than one picked at a slant from the
    table: a slanted pre-grasp sits low beside A, and the arm's way to it may sweep A off the table."""
    # the grasps A can be placed with (any approach): none means no start can help
    placeable = antipodal_grasps(mesh, com, friction, grasps_per_pose, obstacles, planes, seed=seed, sample=sample, loads=loads)
    if not placeable:
        raise ConfigError("A has no grasp a 2F-85 can place it with: every antipodal grasp is wider than the "
                          f"{gripper.MAX_GRASP_WIDTH * 1000:.0f} mm stroke allows, meets A's contacts at a point, or puts the "
                          "fingers into B, the table or the wall when A is assembled")
    poses = stable_poses(mesh, com, symmetry)
    args = (mesh, com, symmetry, friction, obstacles, planes, placeable, seed, sample, grasps_per_pose, loads)
    notes: list[str] = []
    # A's stable poses, A as it sits assembled, and A turned so that a grasp it can be placed with points straight
    # down (a ring slid onto a post is gripped from the side when placed: it waits on its edge); the least turn from
    # how A sits assembled first, as for table poses, then the most probable
    candidates = [(p.T_support_a, p.probability) for p in poses if p.probability >= MIN_PROBABILITY]
    candidates += [(as_assembled(mesh), 0.0)] + [(grasp_down(mesh, g.T_a_tcp), 0.0) for g in placeable]
    candidates.sort(key=lambda c: (round(math.degrees(reorientation(c[0], symmetry))), -c[1]))
    from_above: dict[tuple[float, int], list[GraspCandidate]] = {}
    for tiers in (PICK_TIERS[:-1], PICK_TIERS[-1:]):
        within = f"within {math.degrees(math.acos(tiers[-1])):.0f} deg of down"
        if not force_stand:
            start = _table_start(poses, tiers, max_rest_poses, *args)
            if start is not None:
                return dataclasses.replace(start, notes=(*notes, *start.notes))
            notes.append(f"none of {len(poses)} stable poses on the table is steady (>= {MIN_TIP_DEG:g} deg to tip, probability "
                         f">= {MIN_PROBABILITY:g}) with a grasp {within} clear of the table: A starts on a stand")
        start = _stand_start(candidates, tiers, from_above, *args)
        if start is not None:
            return dataclasses.replace(start, notes=(*notes, *start.notes))
        notes.append(f"no stand holds A with a grasp {within}")
    raise ConfigError("A has no grasp a 2F-85 can use from above in any stable pose or on a stand (grasps must fit the "
                      f"{gripper.MAX_GRASP_WIDTH * 1000:.0f} mm stroke with the fingers clear of A, of B assembled and of "
                      "the table); the part may be too large or too round to hold")


def _table_start(poses: Sequence[StablePose], tiers: Sequence[float], max_rest_poses: int, mesh: trimesh.Trimesh,
                 com: np.ndarray, symmetry: Symmetry, friction: float, obstacles: np.ndarray, planes: Sequence[Plane],
                 placeable: Sequence[GraspCandidate], seed: int, sample: SurfaceSample | None, grasps_per_pose: int,
                 loads: Sequence[np.ndarray]) -> Start | None:
    """The steady table poses with grasps from above of one of ``tiers`` (cosines to down, steepest first), each with
    the grasps of its steepest tier that has any; None when no pose has any."""
    steady = [p for p in poses if p.probability >= MIN_PROBABILITY and math.degrees(p.tip) >= MIN_TIP_DEG]
    # the pose nearest to how A sits assembled first (the least turn in the hand), the most probable among equals;
    # poses that need a much larger turn are left out, so a trial's difficulty does not hang on its seed's draw
    turns = {id(p): reorientation(p.T_support_a, symmetry) for p in steady}
    steady.sort(key=lambda p: (round(math.degrees(turns[id(p)])), -p.probability))
    rest: list[RestPose] = []
    found: list[GraspCandidate] = []
    notes: list[str] = []
    for pose in steady:
        if len(rest) >= max_rest_poses:
            break
        if rest and turns[id(pose)] > turns[id(steady[0])] + math.radians(REORIENT_SLACK_DEG):
            break
        down_a = pose.T_support_a[:3, :3].T @ np.array([0.0, 0.0, -1.0])
        table = [*planes, Plane.table(pose.T_support_a)]
        gs: list[GraspCandidate] = []
        for cos in tiers:  # the steepest picks there are (see PICK_TIERS)
            gs = antipodal_grasps(mesh, com, friction, grasps_per_pose, obstacles, table, (down_a, cos), seed=seed, sample=sample,
                                  loads=[*loads, down_a])
            # the planner picks with any symmetric variant of a grasp and places with any other: a placeable grasp
            # of which some variant points down here serves too
            gs = keep_levered(gs + [placeable[i] for i in reachable(placeable, pose.T_support_a, symmetry, cos)], com,
                              [*loads, down_a])
            if gs:
                break
        if gs:
            rest.append(RestPose(pose.T_support_a))
            found += gs
            notes.append(f"rest pose on the table: probability {pose.probability:.2f}, tips at {math.degrees(pose.tip):.0f} deg, "
                         f"{math.degrees(turns[id(pose)]):.0f} deg from how A sits assembled, {len(gs)} grasps from above "
                         f"(within {math.degrees(math.acos(cos)):.0f} deg of down)")
    return Start(tuple(rest), tuple(found), tuple(notes)) if rest else None


def _stand_start(candidates: Sequence[tuple[np.ndarray, float]], tiers: Sequence[float],
                 from_above: dict[tuple[float, int], list[GraspCandidate]], mesh: trimesh.Trimesh, com: np.ndarray,
                 symmetry: Symmetry, friction: float, obstacles: np.ndarray, planes: Sequence[Plane],
                 placeable: Sequence[GraspCandidate], seed: int, sample: SurfaceSample | None, grasps_per_pose: int,
                 loads: Sequence[np.ndarray]) -> Start | None:
    """A on a stand in the first of ``candidates`` (T_support_a on z = 0, with a probability) that has a grasp of one of
    ``tiers`` and a stand that holds A: every tier with room for a pose estimate that is off (:data:`POSE_ALLOWANCE`)
    first, then without. ``from_above`` keeps each (tier, candidate)'s grasps between calls. None when none does."""
    for allowance in (POSE_ALLOWANCE, 0.0):
        for cos in tiers:
            for k, (T0, _) in enumerate(candidates):
                if (cos, k) not in from_above:
                    down_a = T0[:3, :3].T @ np.array([0.0, 0.0, -1.0])
                    gs = antipodal_grasps(mesh, com, friction, grasps_per_pose, obstacles, planes, (down_a, cos), seed=seed,
                                          sample=sample, loads=[*loads, down_a])
                    # a placeable grasp of which some symmetric variant points down here serves too (see the table poses)
                    gs += [g for g in placeable if any(float((T0 @ Tv)[:3, 2] @ [0.0, 0.0, -1.0]) >= cos
                                                       for _, Tv in grasp_variants([g], symmetry, T0))]
                    from_above[cos, k] = keep_levered(gs, com, [*loads, down_a])
                gs = from_above[cos, k]
                if not gs:
                    continue
                stand = build_stand(mesh, com, gs, symmetry, T0, seed, down_cos=cos, allowance=allowance)
                if stand is None:
                    continue
                note = (f"stand: {len(stand.part.collision or ())} columns, A {stand.T_support_a[2, 3] - T0[2, 3]:.3f} m up, "
                        f"{len(stand.grasp_indices)} grasps from above (within {math.degrees(math.acos(cos)):.0f} deg of down), "
                        f"{allowance * 1000:.0f} mm of room for a pose estimate that is off")
                return Start((RestPose(stand.T_support_a, stand.part),), tuple(gs[i] for i in stand.grasp_indices), (note,))
    return None


def _cradle(mesh: trimesh.Trimesh, com: np.ndarray, T_support_a: np.ndarray, carve: list[tuple[np.ndarray, float]],
            seed: int, allowance: float = 0.0) -> Part | None:
    """The stand's columns under A placed by ``T_support_a``, the gripper's space of each ``carve`` grasp (T_a_tcp,
    width) cut away, its boxes grown by ``allowance`` [m] across and along the approach; None when what is left would
    not hold A."""
    pts = transform_points(T_support_a, sample_surface(mesh, 60000, seed).points)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    cell = max(0.0015, float((hi - lo)[:2].max()) / 100.0)
    origin = lo[:2] - RIM_WIDTH - 2 * cell
    n = np.ceil((hi[:2] + RIM_WIDTH + 2 * cell - origin) / cell).astype(int)
    idx = np.floor((pts[:, :2] - origin) / cell).astype(int)
    under = np.full(n, np.inf)
    np.minimum.at(under, (idx[:, 0], idx[:, 1]), pts[:, 2])
    # a cell's pocket is what A's underside allows over its neighbours (sideways clearance, and no column
    # corner standing proud of the surface between sample points)
    reach = int(math.ceil(STAND_CLEARANCE / cell)) + 1
    pocket = ndimage.minimum_filter(under, size=2 * reach + 1, mode="constant", cval=np.inf) - STAND_CLEARANCE
    depth = min(MAX_POCKET_DEPTH, 0.35 * float(hi[2] - lo[2]))
    rim = lo[2] + depth
    c = transform_points(T_support_a, np.asarray(com, float)[None])[0]
    if c[2] - lo[2] > MAX_COM_OVER_POCKET * depth:  # top-heavy over a shallow pocket: it would lean out of it
        return None
    footprint = ndimage.binary_dilation(np.isfinite(under), iterations=int(math.ceil(RIM_WIDTH / cell)))
    top = np.where(footprint, np.minimum(pocket, rim), 0.0)
    # the gripper's space, around each carved grasp and on its way in (pre-grasp 80 mm back along its approach)
    for T_a_tcp, width in carve:
        for back in (0.0, 0.04, 0.08):
            T = T_support_a @ T_a_tcp @ make_pose(translation=[0.0, 0.0, -back])
            for b_lo, b_hi in gripper.envelope_boxes(width):
                b_lo, b_hi = b_lo - [allowance, allowance, 0.0], b_hi + allowance
                g = [np.linspace(b_lo[k], b_hi[k], max(2, int(math.ceil((b_hi[k] - b_lo[k]) / _CARVE_STEP)) + 1)) for k in range(3)]
                lattice = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3)
                q = transform_points(T, lattice)
                j = np.floor((q[:, :2] - origin) / cell).astype(int)
                inside = np.all((j >= 0) & (j < n), axis=1)
                env = np.full(n, np.inf)
                np.minimum.at(env, (j[inside, 0], j[inside, 1]), q[inside, 2])
                env = ndimage.minimum_filter(env, size=3, mode="constant", cval=np.inf)
                top = np.minimum(top, env - CARVE_MARGIN)
    top = np.where(top >= 0.002, top, 0.0)
    # A must rest on what is left: columns that reach A's underside (within the clearance and a cell) under it,
    # their hull round A's centre of mass with some margin
    touching = np.isfinite(under) & (top > 0) & (top >= under - STAND_CLEARANCE - 2 * cell)
    ii, jj = np.nonzero(touching)
    if len(ii) < 3:
        return None
    xy = origin + (np.stack([ii, jj], 1) + 0.5) * cell
    try:
        hull = ConvexHull(xy)
    except QhullError:
        return None
    if float(-(hull.equations[:, :2] @ c[:2] + hull.equations[:, 2]).max()) < 2 * cell:
        return None
    boxes = _columns(top, origin, cell)
    if not boxes or len(boxes) > MAX_STAND_PIECES:
        return None
    pieces = [trimesh.creation.box(bounds=np.array([[x0, y0, 0.0], [x1, y1, z]])) for x0, y0, x1, y1, z in boxes]
    mesh_out = trimesh.boolean.union(pieces, engine="manifold") if len(pieces) > 1 else pieces[0]
    return Part("stand", mesh_out, STAND_MASS, 0.8, (0.55, 0.40, 0.25, 1.0), tuple(pieces))


def _columns(top: np.ndarray, origin: np.ndarray, cell: float, step: float = COLUMN_STEP) -> list[tuple[float, ...]]:
    """Boxes (x0, y0, x1, y1, height) covering the height grid ``top`` (0 = nothing): heights floored to ``step`` (a
    column never rises above the grid), then each rectangle of equal height grown greedily, first along y, then x."""
    q = np.where(top > 0, np.floor(top / step) * step, 0.0)
    done = q <= 0
    nx, ny = q.shape
    out: list[tuple[float, ...]] = []
    for i in range(nx):
        for j in range(ny):
            if done[i, j]:
                continue
            h = q[i, j]
            j1 = j
            while j1 + 1 < ny and not done[i, j1 + 1] and q[i, j1 + 1] == h:
                j1 += 1
            i1 = i
            while i1 + 1 < nx and np.all(~done[i1 + 1, j : j1 + 1]) and np.all(q[i1 + 1, j : j1 + 1] == h):
                i1 += 1
            done[i : i1 + 1, j : j1 + 1] = True
            out.append((origin[0] + i * cell, origin[1] + j * cell, origin[0] + (i1 + 1) * cell, origin[1] + (j1 + 1) * cell, float(h)))
    return out
