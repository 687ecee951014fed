"""Physical success per task, judged after release and settling with the gripper open and clear of A.

A trial succeeds when all of these hold (mature suites' pattern, DESIGN.md §6):

1. released: the pads are open wider than A's grasp width and no gripper geom
   touches A;
2. settled: A's speed is below ``max_speed`` [m/s] and ``max_spin`` [rad/s];
3. pose: A's pose relative to B is within the task's translation/rotation
   tolerance of the canonical assembled relative pose, modulo A's symmetry;
4. the task's physical meaning, from the generator's ``features`` (B frame):
   cup — the lid's underside rests on the rim (within ``seat_tol``) and is level;
   flower — the stem's foot is inside the neck radius and below the rim;
   bread — the slice's bottom corners are inside the slot's footprint and at
   least half its height is below the slot top;
   plug — both pins are inside their holes to at least ``min_pin_depth`` of
   their length.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from ..families.base import ObjectPair
from ..geometry import invert_pose, relative_pose_error, transform_points
from ..tasks import SuccessSpec


@dataclass(frozen=True)
class CheckResult:
    success: bool
    failure: str | None
    detail: str
    t_err: float  # [m]
    r_err: float  # [rad]


@dataclass(frozen=True)
class CheckConfig:
    max_speed: float = 0.01  # [m/s]
    max_spin: float = 0.2  # [rad/s]
    seat_tol: float = 0.003  # [m] lid underside to rim
    level_tol: float = math.radians(5.0)
    min_pin_depth: float = 0.7  # fraction of the pin length inside the hole


def _cup(T_b_a: np.ndarray, f: Mapping[str, float], cfg: CheckConfig) -> str | None:
    seat = float(T_b_a[2, 3] + f["lid_seat_z"]) - f["rim_z"]
    tilt = math.acos(float(np.clip(T_b_a[2, 2], -1.0, 1.0)))
    if abs(seat) > cfg.seat_tol or tilt > cfg.level_tol:
        return f"lid_not_seated: underside {seat * 1000:+.1f} mm from the rim, tilted {math.degrees(tilt):.1f} deg"
    return None


def _flower(T_b_a: np.ndarray, f: Mapping[str, float], cfg: CheckConfig) -> str | None:
    foot = transform_points(T_b_a, np.array([[0.0, 0.0, f["stem_bottom_z"]]]))[0]
    r = float(np.hypot(foot[0], foot[1]))
    if r > f["neck_inner_radius"] or foot[2] > f["rim_z"]:
        return f"stem_not_in_neck: stem foot {r * 1000:.1f} mm off axis, {(foot[2] - f['rim_z']) * 1000:+.0f} mm from the rim"
    return None


def _bread(T_b_a: np.ndarray, f: Mapping[str, float], cfg: CheckConfig, pair: ObjectPair) -> str | None:
    lo, hi = pair.a.mesh.bounds
    corners = np.array([[x, y, lo[2]] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    c = transform_points(T_b_a, corners)
    inside = np.all(np.abs(c[:, 0]) <= f["slot_half_x"]) and np.all(np.abs(c[:, 1]) <= f["slot_half_y"])
    depth = f["slot_top_z"] - float(c[:, 2].max())  # how far the highest bottom corner is below the slot top
    if not inside or depth < 0.5 * f["bread_height"]:
        return f"bread_not_in_slot: bottom {'inside' if inside else 'outside'} the slot, {depth * 1000:.0f} mm below its top"
    return None


def _plug(T_b_a: np.ndarray, f: Mapping[str, float], cfg: CheckConfig) -> str | None:
    # pin tips in A's frame: at the front face minus the pin length, both sides of the centre
    tips_a = np.array([[sx * f["pin_offset_x"], f["socket_face_y"] - f["pin_length"], 0.0] for sx in (-1.0, 1.0)])
    tips = transform_points(T_b_a, tips_a)
    depth = f["socket_face_y"] - tips[:, 1]  # inside the holes along -y
    lateral_ok = np.all(np.abs(np.abs(tips[:, 0]) - f["pin_offset_x"]) <= f["pin_half_x"] + 0.002) and np.all(
        np.abs(tips[:, 2]) <= f["pin_half_z"] + 0.002)
    if not lateral_ok or np.any(depth < cfg.min_pin_depth * f["pin_length"]):
        return f"pins_not_inserted: pin depths {depth.min() * 1000:.1f}/{depth.max() * 1000:.1f} mm of {f['pin_length'] * 1000:.0f} mm"
    return None


_TASK_CHECKS: dict[str, Callable[..., str | None]] = {"cup": _cup, "flower": _flower, "plug": _plug}


def task_predicate(generator: str, T_b_a: np.ndarray, pair: ObjectPair, cfg: CheckConfig) -> str | None:
    """The task's physical condition; a failure string ``reason: detail`` or None."""
    if generator == "bread":
        return _bread(T_b_a, pair.features, cfg, pair)
    fn = _TASK_CHECKS.get(generator)
    return None if fn is None else fn(T_b_a, pair.features, cfg)


def check_assembly(T_world_a: np.ndarray, T_world_b: np.ndarray, pair: ObjectPair, generator: str,
                   success: SuccessSpec, cfg: CheckConfig | None = None) -> CheckResult:
    """Pose tolerance + task predicate, from poses alone (release/settle are checked by :func:`check_trial`)."""
    cfg = cfg or CheckConfig()
    t_err, r_err = relative_pose_error(T_world_a, T_world_b, pair.symmetry_a, pair.a.mesh.bounds.mean(0))
    T_b_a = invert_pose(T_world_b) @ T_world_a
    pred = task_predicate(generator, T_b_a, pair, cfg)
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
    import mujoco

    cfg = cfg or CheckConfig()
    m, d = scene.model, scene.data
    T_a, T_b = scene.pose_a(), scene.pose_b()
    t_err, r_err = relative_pose_error(T_a, T_b, scene.pair.symmetry_a, scene.center_a_local)
    gap = scene.robot_ids.pad_gap(m, d)
    if gap < grasp_width + 0.002:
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
    return check_assembly(T_a, T_b, scene.pair, scene.task.generator, scene.task.success, cfg)
