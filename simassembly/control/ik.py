"""Inverse kinematics of the TCP with mink: single poses, straight TCP lines and checked joint paths.

The IK model is the robot on its arena (table, and the wall for wall-mounted tasks) and nothing
else: the objects are not obstacles for IK. Differential IK (mink, QP solver daqp) iterates from a
seed with joint limits and a gripper-vs-table/wall distance limit; a posture task keeps the
solution near the seed so consecutive solves along a line stay on one arm branch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import mink
import mujoco
import numpy as np

from ..sim import robot
from ..sim.scene import add_arena
from ..tasks import TaskSpec


@dataclass(frozen=True)
class IKConfig:
    """Gains, weights, tolerances and limits of :class:`IKSolver`."""

    # task weights (mink costs: the QP weighs error times cost)
    position_cost: float = 1.0  # [1/m] TCP position error
    orientation_cost: float = 0.5  # [1/rad] TCP orientation error
    lm_damping: float = 1e-3  # Levenberg-Marquardt damping of the TCP task (unitless)
    posture_cost_arm: float = 1e-3  # [1/rad] pull of the arm joints towards the seed: a tie-breaker only
    posture_cost_other: float = 10.0  # [1/rad] pull of every other joint (the gripper's): they stay put
    # the iteration
    dt: float = 0.05  # [s] integration step of one differential-IK iteration
    damping: float = 1e-3  # Tikhonov damping of the QP (unitless)
    solver: str = "daqp"  # QP backend
    max_iters: int = 400  # iterations before a solve counts as not converged
    pos_tol: float = 5e-4  # [m] converged when the TCP position error is below this ...
    rot_tol: float = 5e-3  # [rad] ... and the orientation error below this
    joint_limit_tol: float = 1e-6  # [rad] a converged solution may exceed a joint limit by this much
    # the gripper against table and wall
    collision_margin: float = 0.002  # [m] distance the velocity limit keeps the gripper from table and wall
    collision_detection_distance: float = 0.25  # [m] geom pairs closer than this are constrained
    clearance_accept_fraction: float = 0.5  # a solution must clear by this fraction of the margin (the limit is linearised)
    clearance_probe_distance: float = 0.1  # [m] distance queries stop looking beyond this (it reads as this)
    # lines and joint paths
    cartesian_step: float = 0.01  # [m] TCP spacing of the solves along a straight line
    max_joint_jump: float = 0.5  # [rad] largest joint change between consecutive line solves: more is a branch switch
    joint_path_points: int = 24  # points checked along a straight joint-space path


@lru_cache(maxsize=4)
def _ik_model(mount: str, wall_x: float) -> mujoco.MjModel:
    """Robot + table (+ wall at x = ``wall_x`` [m]) only: the objects are not obstacles for IK."""
    spec = robot.robot_spec()
    add_arena(spec, mount, wall_x)
    return spec.compile()


class IKSolver:
    """mink differential IK on the TCP site with joint limits and gripper-vs-table/wall avoidance.

    Stateful only through its scratch configuration: every call sets it from its own inputs.
    """

    def __init__(self, task: TaskSpec, config: IKConfig | None = None):
        cfg = self.cfg = config or IKConfig()
        self.model = _ik_model(task.mount, float(task.initial_pose.wall_x))
        self.ids = robot.RobotIds.from_model(self.model)
        self.configuration = mink.Configuration(self.model)
        self.frame_task = mink.FrameTask(frame_name=robot.TCP_SITE, frame_type="site", position_cost=cfg.position_cost,
                                         orientation_cost=cfg.orientation_cost, lm_damping=cfg.lm_damping)
        cost = np.full(self.model.nv, cfg.posture_cost_other)
        cost[self.ids.arm_dof_adr] = cfg.posture_cost_arm
        self.posture_task = mink.PostureTask(model=self.model, cost=cost)
        obstacles = [n for n in ("table", "wall") if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, n) >= 0]
        colliders = robot.gripper_geom_names(self.model)  # collision geoms only
        self.pairs = [(self.model.geom(c).id, self.model.geom(o).id) for c in colliders for o in obstacles]
        self.limits = [
            mink.ConfigurationLimit(model=self.model),
            mink.CollisionAvoidanceLimit(model=self.model, geom_pairs=[(colliders, obstacles)],
                                         minimum_distance_from_collisions=cfg.collision_margin,
                                         collision_detection_distance=cfg.collision_detection_distance),
        ]
        arm_joints = np.array([self.model.joint(n).id for n in robot.ARM_JOINTS])
        self.q_lo, self.q_hi = self.model.jnt_range[arm_joints, 0], self.model.jnt_range[arm_joints, 1]  # [rad]
        self.q_template = self.model.qpos0.copy()
        self.n_solves = 0
        self.n_iters = 0

    def full_q(self, q_arm: np.ndarray) -> np.ndarray:
        """The IK model's qpos with the arm at ``q_arm`` [rad] and the gripper at its reference."""
        q = self.q_template.copy()
        q[self.ids.arm_qpos_adr] = q_arm
        return q

    def solve(self, T_world_tcp: np.ndarray, q_seed: np.ndarray) -> np.ndarray | None:
        """Arm joints [rad] putting the TCP at ``T_world_tcp`` (4x4 [m]), iterated from ``q_seed`` [rad];
        None when it does not converge, ends outside the joint limits or the gripper meets table/wall."""
        cfg = self.cfg
        self.n_solves += 1
        q = self.full_q(q_seed)
        self.configuration.update(q)
        self.posture_task.set_target(q)
        self.frame_task.set_target(mink.SE3.from_matrix(T_world_tcp))
        for _ in range(cfg.max_iters):
            self.n_iters += 1
            err = self.frame_task.compute_error(self.configuration)
            if np.linalg.norm(err[:3]) < cfg.pos_tol and np.linalg.norm(err[3:]) < cfg.rot_tol:
                q_arm = self.configuration.q[self.ids.arm_qpos_adr].copy()
                if np.any(q_arm < self.q_lo - cfg.joint_limit_tol) or np.any(q_arm > self.q_hi + cfg.joint_limit_tol):
                    return None
                # the velocity limit is linearised: confirm the gripper really clears table and wall
                return q_arm if self.clearance() >= cfg.clearance_accept_fraction * cfg.collision_margin else None
            vel = mink.solve_ik(configuration=self.configuration, tasks=[self.frame_task, self.posture_task], dt=cfg.dt,
                                solver=cfg.solver, damping=cfg.damping, limits=self.limits)
            self.configuration.integrate_inplace(vel, cfg.dt)
        return None

    def clearance(self) -> float:
        """Smallest gripper-to-table/wall distance [m] at the current IK configuration."""
        d, probe = self.configuration.data, self.cfg.clearance_probe_distance
        return min((mujoco.mj_geomDistance(self.model, d, g1, g2, probe, None) for g1, g2 in self.pairs), default=1.0)

    def joint_path(self, q_start: np.ndarray, q_end: np.ndarray, min_tcp_z: float) -> np.ndarray | None:
        """Straight joint-space path (``joint_path_points``, 6) [rad], or None if the TCP dips below
        ``min_tcp_z`` [m] or the gripper meets table/wall on the way."""
        site = self.model.site(robot.TCP_SITE).id
        qs = np.linspace(q_start, q_end, self.cfg.joint_path_points)
        for q in qs[1:-1]:
            self.configuration.update(self.full_q(q))
            if self.configuration.data.site_xpos[site][2] < min_tcp_z or self.clearance() < 0.0:
                return None
        return qs

    def solve_line(self, T_world_tcp_start: np.ndarray, T_world_tcp_end: np.ndarray, q_start: np.ndarray) -> np.ndarray | None:
        """Joint waypoints (K, 6) [rad] along the straight TCP line (positions linear, rotations slerped),
        one solve every ``cartesian_step``, each seeded from the last; ``q_start`` [rad] is the first row.
        None when a solve fails or jumps (a branch switch)."""
        dist = float(np.linalg.norm(T_world_tcp_end[:3, 3] - T_world_tcp_start[:3, 3]))
        n = max(2, int(math.ceil(dist / self.cfg.cartesian_step)) + 1)
        a, b = mink.SE3.from_matrix(T_world_tcp_start), mink.SE3.from_matrix(T_world_tcp_end)
        qs = [q_start]
        for s in np.linspace(0.0, 1.0, n)[1:]:
            q = self.solve(a.interpolate(b, float(s)).as_matrix(), qs[-1])
            if q is None or np.max(np.abs(q - qs[-1])) > self.cfg.max_joint_jump:
                return None
            qs.append(q)
        return np.array(qs)
