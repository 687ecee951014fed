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
from ..geometry import make_pose, rot_x, rot_z
from .spec import TaskSpec

TABLE_TOP_Z = 0.0  # [m]
MAX_PLACEMENT_TRIES = 200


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
            # canonical +y (out of the wall) -> world -x: turn +90 deg about z, then roll about the wall normal
            R = rot_x(_uniform(rng, ip.b_roll)) @ rot_z(math.pi / 2)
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
