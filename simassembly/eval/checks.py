"""Physical success per task, judged after release and settling with the gripper open and clear of A.

A trial succeeds when all of these hold (docs/design.md, "Success checks"):

1. released: the pads are open wider than A's grasp width and no gripper geom
   touches A;
2. settled: A's speed is below ``max_speed`` [m/s] and ``max_spin`` [rad/s];
3. pose: A's pose relative to B is within the task's translation/rotation
   tolerance of the canonical assembled relative pose, modulo A's symmetry;
4. the family's physical predicate (``Family.check`` in ``families/<name>.py``, with the
   thresholds of the task file's ``[success]``), e.g. the lid seated on the rim and level, both
   pins in their holes to 70% of their length.

Checks 1-3 are the same for every family and live here only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from ..families import ObjectPair, get_family
from ..geometry import invert_pose, relative_pose_error
from ..tasks import TaskSpec


@dataclass(frozen=True)
class CheckResult:
    success: bool
    failure: str | None
    detail: str
    t_err: float  # [m]
    r_err: float  # [rad]


@dataclass(frozen=True)
class CheckConfig:
    """The generic checks' thresholds (every family's own ones are in its task file's ``[success]``)."""

    max_speed: float = 0.01  # [m/s] A at rest
    max_spin: float = 0.2  # [rad/s]
    release_margin: float = 0.002  # [m] pads open at least this much wider than the grasp width


def check_assembly(T_world_a: np.ndarray, T_world_b: np.ndarray, pair: ObjectPair, task: TaskSpec) -> CheckResult:
    """Pose tolerance + the family's predicate, from poses alone (release/settle are checked by :func:`check_trial`)."""
    success = task.success
    t_err, r_err = relative_pose_error(T_world_a, T_world_b, pair.symmetry_a, pair.a.mesh.bounds.mean(0))
    T_b_a = invert_pose(T_world_b) @ T_world_a
    pred = get_family(task.family).check(T_b_a, pair, success.criteria)
    if pred is not None:
        reason, _, detail = pred.partition(": ")
        return CheckResult(False, reason, detail, t_err, r_err)
    if t_err > success.max_translation or r_err > success.max_rotation:
        return CheckResult(False, "pose_out_of_tolerance",
                           f"{t_err * 1000:.1f} mm / {math.degrees(r_err):.1f} deg vs "
                           f"{success.max_translation * 1000:.0f} mm / {math.degrees(success.max_rotation):.0f} deg",
                           t_err, r_err)
    return CheckResult(True, None, "", t_err, r_err)


def check_trial(scene, grasp_width: float, cfg: CheckConfig | None = None) -> CheckResult:
    """The full physical check on a settled scene: released, settled, then :func:`check_assembly`."""
    cfg = cfg or CheckConfig()
    m, d = scene.model, scene.data
    T_a, T_b = scene.pose_a(), scene.pose_b()
    t_err, r_err = relative_pose_error(T_a, T_b, scene.pair.symmetry_a, scene.center_a_local)
    gap = scene.robot_ids.pad_gap(m, d)
    if gap < grasp_width + cfg.release_margin:
        return CheckResult(False, "not_released", f"pads {gap * 1000:.0f} mm apart", t_err, r_err)
    gripper_geoms = set(scene.gripper_geoms.tolist())
    a_geoms = set(scene.a_geoms.tolist())
    for c in d.contact[: d.ncon]:
        g1, g2 = int(c.geom1), int(c.geom2)
        if (g1 in gripper_geoms and g2 in a_geoms) or (g2 in gripper_geoms and g1 in a_geoms):
            return CheckResult(False, "not_released", "the gripper still touches A", t_err, r_err)
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, scene.body_a, vel, 0)
    if np.linalg.norm(vel[3:]) > cfg.max_speed or np.linalg.norm(vel[:3]) > cfg.max_spin:
        return CheckResult(False, "not_settled", f"A moves at {np.linalg.norm(vel[3:]) * 1000:.0f} mm/s", t_err, r_err)
    return check_assembly(T_a, T_b, scene.pair, scene.task)
