"""A trial's random initial pose: where B, A's support (table spot or stand) and A start, world frame.

World frame: the tabletop is z = 0, the robot base at the origin, +x away from the robot. Needs
meshes only (no simulator), so a task file is checked by drawing one pose when it is loaded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

from ..errors import ConfigError
from ..families.base import ObjectPair
from ..geometry import axis_angle_to_matrix, make_pose, rot_x, rot_z
from .spec import TaskSpec

TABLE_TOP_Z = 0.0  # [m]
MAX_PLACEMENT_TRIES = 200


#: B on the wall: canonical +y (out of the wall) -> world -x, a turn of +90 deg about z; the scene then rolls it
#: about the wall normal (world x). B on the table stands upright (canonical = world axes), turned about world z.
WALL_MOUNT_ROTATION = rot_z(math.pi / 2)
_WORLD_X, _WORLD_Z = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class InitialPose:
    """Sampled start of a trial: where B, A and A's support (table spot or stand) are, world frame."""

    T_world_b: np.ndarray
    T_world_support: np.ndarray
    T_world_a: np.ndarray
    rest_index: int


def _uniform(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])


def _footprint_radius(mesh: trimesh.Trimesh, T: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre (xy) and radius [m] of a circle around a mesh's footprint placed at ``T``."""
    pts = trimesh.transformations.transform_points(mesh.vertices, T)[:, :2]
    c = 0.5 * (pts.min(0) + pts.max(0))
    return c, float(np.linalg.norm(pts - c, axis=1).max())


def sample_initial_pose(task: TaskSpec, pair: ObjectPair, rng: np.random.Generator) -> InitialPose:
    """Random B pose (table: position + yaw; wall: position on the wall + roll) and A on its support, not overlapping."""
    ip = task.initial_pose
    for _ in range(MAX_PLACEMENT_TRIES):
        if task.mount == "wall":
            R = rot_x(_uniform(rng, ip.b_roll)) @ WALL_MOUNT_ROTATION
            T_world_b = make_pose(R, [ip.wall_x, _uniform(rng, ip.b_y), _uniform(rng, ip.b_z)])
        else:
            T_world_b = make_pose(rot_z(_uniform(rng, ip.b_yaw)), [_uniform(rng, ip.b_x), _uniform(rng, ip.b_y), TABLE_TOP_Z])
        rest_index = int(rng.integers(len(pair.rest_poses)))
        rest = pair.rest_poses[rest_index]
        T_world_support = make_pose(rot_z(_uniform(rng, ip.a_yaw)), [_uniform(rng, ip.a_x), _uniform(rng, ip.a_y), TABLE_TOP_Z])
        T_world_a = T_world_support @ rest.T_support_a
        if task.mount == "wall":
            return InitialPose(T_world_b, T_world_support, T_world_a, rest_index)
        cb, rb = _footprint_radius(pair.b.mesh, T_world_b)
        ca, ra = _footprint_radius(pair.a.mesh, T_world_a)
        if rest.stand is not None:
            cs, rs = _footprint_radius(rest.stand.mesh, T_world_support)
            if np.linalg.norm(cs - cb) < rs + rb + 0.03:
                continue
        if np.linalg.norm(ca - cb) >= ra + rb + 0.03:
            return InitialPose(T_world_b, T_world_support, T_world_a, rest_index)
    raise ConfigError(f"task {task.name!r}: no non-overlapping initial pose in {MAX_PLACEMENT_TRIES} tries; widen [initial_pose]")


# ----------------------------------------------------------------------------- the placement prior
def nearest_turn(R_est: np.ndarray, bases: list[np.ndarray], axis: np.ndarray) -> np.ndarray:
    """The rotation ``R_axis(θ) @ M`` nearest to ``R_est`` (3x3) over ``M`` in ``bases`` and every angle θ about the
    world unit vector ``axis``. For one M the best θ has a closed form: trace(R_est^T R_axis(θ) M) is
    ``a cos θ + b sin θ + c`` with N = M R_est^T, a = tr N - uᵀNu and b = tr([u]x N), so θ = atan2(b, a); the
    largest trace is the smallest geodesic angle."""
    return _nearest_turn(R_est, bases, axis)[0]


def _nearest_turn(R_est: np.ndarray, bases: list[np.ndarray], axis: np.ndarray) -> tuple[np.ndarray, int]:
    """:func:`nearest_turn` and the index of the base it turned."""
    u = np.asarray(axis, dtype=float)
    K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])  # [u]x: tr(K N) is b
    best, best_i, best_score = np.eye(3), -1, -np.inf
    for i, M in enumerate(bases):
        N = M @ R_est.T
        uNu = float(u @ N @ u)
        a, b = float(np.trace(N)) - uNu, float(np.trace(K @ N))
        theta = math.atan2(b, a)
        score = a * math.cos(theta) + b * math.sin(theta) + uNu
        if score > best_score:
            best, best_i, best_score = axis_angle_to_matrix(u, theta) @ M, i, score
    return best, best_i


def _turned_about_centre(T_est: np.ndarray, R: np.ndarray, centre_local: np.ndarray) -> np.ndarray:
    """``T_est`` given the rotation ``R``, turned about its own estimated centre (which stays where it was)."""
    centre_world = T_est[:3, :3] @ centre_local + T_est[:3, 3]
    return make_pose(R, centre_world - R @ centre_local)


def hold_to_placement(task: TaskSpec, pair: ObjectPair, T_world_a_est: np.ndarray, T_world_b_est: np.ndarray,
                      n_continuous: int = 36) -> tuple[np.ndarray, np.ndarray]:
    """Pose estimates (4x4, world [m]) held to the placements the cell gives a trial's objects before it starts
    (:func:`sample_initial_pose`): A lies on its support in one of its rest poses, turned about the vertical; B stands
    upright on the table turned about the vertical, or lies flush on the wall turned about the wall's normal.

    Each estimate keeps its centre (the mesh's bounding-box centre) and gets the nearest such orientation, A's and
    B's symmetries included (``n_continuous`` samples about a continuous axis), so only the tilt that the support
    rules out is removed. The heights the support fixes are held too: B's frame on the table top (or on the wall's
    plane), and A's centre at its rest pose's height when that rest pose lies on the table; on a stand (a rack
    the planner does not model) A keeps its estimated height. What is left of the error (the turn about the
    support's normal, the position along the support) is the policy's. A robot knows its table, its wall and its
    parts' stable poses without looking; docs/design.md, "Estimate refinement"."""
    syms_a = pair.symmetry_a.elements(n_continuous)
    rests = [(rp, S) for rp in pair.rest_poses for S in syms_a]
    R_a, i_a = _nearest_turn(T_world_a_est[:3, :3], [rp.T_support_a[:3, :3] @ S for rp, S in rests], _WORLD_Z)
    base_b = WALL_MOUNT_ROTATION if task.mount == "wall" else np.eye(3)
    R_b = nearest_turn(T_world_b_est[:3, :3], [base_b @ S for S in pair.symmetry_b.elements(n_continuous)],
                       _WORLD_X if task.mount == "wall" else _WORLD_Z)
    centre = lambda part: np.asarray(part.mesh.bounds.mean(0))  # noqa: E731 - the scene's centre of an object
    c_a = centre(pair.a)
    T_a = _turned_about_centre(T_world_a_est, R_a, c_a)
    rp, S = rests[i_a]
    if rp.stand is None:
        # the frame T_support_a @ S is A placed as it starts (a symmetry keeps the origin): its centre's height
        h = float((rp.T_support_a[:3, :3] @ S @ c_a + rp.T_support_a[:3, 3])[2]) + TABLE_TOP_Z
        T_a[2, 3] += h - float((T_a[:3, :3] @ c_a + T_a[:3, 3])[2])
    T_b = _turned_about_centre(T_world_b_est, R_b, centre(pair.b))
    if task.mount == "wall":
        T_b[0, 3] = float(task.initial_pose.wall_x)
    else:
        T_b[2, 3] = TABLE_TOP_Z
    return T_a, T_b
