"""Grasp choice and the grasp-and-place trajectory, solved with mink IK.

From the policy's poses (DESIGN.md §3): a grasp frame ``g`` given in A's
canonical frame is at ``T_world_a_est @ g`` now and must end at
``T_world_b_est @ g``. Candidates are A's grasps, their symmetric equivalents
(A's symmetry group) and the parallel jaw's 180-degree turn; a candidate is
kept when every waypoint solves (top-down approach at the pick, within joint
limits, gripper clear of table and wall) and the cheapest in joint motion wins.

Waypoints: pre-grasp -> grasp -> close -> lift -> transit -> pre-insert (offset
against B's insertion axis) -> slow insert -> release -> retreat. Straight-line
segments (approach, lift, insert, retreat) are solved every ``cartesian_step``
and seeded from the previous solution, so the wrist never flips mid-segment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import mink
import mujoco
import numpy as np

from ..errors import PlanningError
from ..families.base import ObjectPair
from ..geometry import axis_angle_to_matrix, make_pose, rot_z, rotation_angle
from ..sim import robot
from ..tasks import TaskSpec
from .insertion import InsertionPlan


@dataclass(frozen=True)
class PlannerConfig:
    """Distances [m], speeds [m/s] or fractions, tolerances [m]/[rad]."""

    pre_grasp_distance: float = 0.08
    lift_height: float = 0.15
    pre_insert_distance: float = 0.07
    retreat_distance: float = 0.10
    approach_speed: float = 0.10
    insert_speed: float = 0.03
    transit_speed_fraction: float = 0.5  # of the UR5e's max joint speed
    transit_speed: float = 0.25  # [m/s] TCP while carrying
    turn_speed: float = 1.0  # [rad/s] TCP while carrying
    carry_clearance: float = 0.03  # [m] A above B's top while carrying
    cartesian_step: float = 0.01
    grasp_open_margin: float = 0.025  # pads open to grasp width + this before closing
    release_margin: float = 0.012  # pads open to grasp width + this to release
    close_time: float = 0.8  # [s]
    release_time: float = 0.6  # [s]
    min_down_cos: float = 0.5  # pick approach within 60 deg of straight down
    symmetry_samples: int = 16  # samples about a continuous symmetry axis
    max_candidates: int = 16  # grasp candidates tried, best first
    ik_pos_tol: float = 5e-4
    ik_rot_tol: float = 5e-3
    ik_max_iters: int = 400
    collision_margin: float = 0.002  # gripper to table/wall [m]


@dataclass
class Segment:
    """Joint waypoints (K,6) traversed in ``duration`` [s] with min-jerk timing; gripper ctrl held or ramped."""

    name: str
    q: np.ndarray
    duration: float
    gripper_start: float
    gripper_end: float


@dataclass
class Plan:
    segments: list[Segment]
    T_a_tcp: np.ndarray  # the chosen grasp in A's canonical frame
    T_world_tcp_grasp: np.ndarray
    T_world_tcp_place: np.ndarray
    grasp_width: float
    candidates_tried: int
    timings: dict[str, float] = field(default_factory=dict)
    # set for tasks with a search insertion: the executor runs it in place of the "insert" segment
    insertion: InsertionPlan | None = None

    @property
    def duration(self) -> float:
        return float(sum(s.duration for s in self.segments))


# ----------------------------------------------------------------------------- IK model
@lru_cache(maxsize=4)
def _ik_model(mount: str, wall_x: float) -> mujoco.MjModel:
    """Robot + table (+ wall) only: the objects are not obstacles for IK."""
    from ..sim.scene import add_arena

    spec = robot.robot_spec()
    add_arena(spec, mount, wall_x)
    return spec.compile()


class IKSolver:
    """mink differential IK on the TCP site with joint limits and gripper-vs-table/wall avoidance."""

    def __init__(self, task: TaskSpec, config: PlannerConfig):
        self.cfg = config
        self.model = _ik_model(task.mount, float(task.initial_pose.wall_x))
        self.ids = robot.RobotIds.from_model(self.model)
        self.configuration = mink.Configuration(self.model)
        self.frame_task = mink.FrameTask(frame_name=robot.TCP_SITE, frame_type="site", position_cost=1.0,
                                         orientation_cost=0.5, lm_damping=1e-3)
        cost = np.full(self.model.nv, 10.0)  # gripper joints stay put
        cost[self.ids.arm_dof_adr] = 1e-3
        self.posture_task = mink.PostureTask(model=self.model, cost=cost)
        obstacles = [n for n in ("table", "wall") if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, n) >= 0]
        colliders = [g for g in robot.gripper_geom_names(self.model)
                     if self.model.geom_contype[self.model.geom(g).id] or self.model.geom_conaffinity[self.model.geom(g).id]]
        self.pairs = [(self.model.geom(c).id, self.model.geom(o).id) for c in colliders for o in obstacles]
        self.limits = [
            mink.ConfigurationLimit(model=self.model),
            mink.CollisionAvoidanceLimit(model=self.model, geom_pairs=[(colliders, obstacles)],
                                         minimum_distance_from_collisions=config.collision_margin,
                                         collision_detection_distance=0.25),
        ]
        self.arm_joint_ids = np.array([self.model.joint(n).id for n in robot.ARM_JOINTS])
        self.q_template = self.model.qpos0.copy()
        self.n_solves = 0
        self.n_iters = 0

    def full_q(self, q_arm: np.ndarray) -> np.ndarray:
        q = self.q_template.copy()
        q[self.ids.arm_qpos_adr] = q_arm
        return q

    def solve(self, T_world_tcp: np.ndarray, q_seed: np.ndarray) -> np.ndarray | None:
        """Arm joints [rad] putting the TCP at ``T_world_tcp``, or None when it does not converge."""
        self.n_solves += 1
        q = self.full_q(q_seed)
        self.configuration.update(q)
        self.posture_task.set_target(q)
        self.frame_task.set_target(mink.SE3.from_matrix(T_world_tcp))
        dt = 0.05
        for _ in range(self.cfg.ik_max_iters):
            self.n_iters += 1
            err = self.frame_task.compute_error(self.configuration)
            if np.linalg.norm(err[:3]) < self.cfg.ik_pos_tol and np.linalg.norm(err[3:]) < self.cfg.ik_rot_tol:
                q_arm = self.configuration.q[self.ids.arm_qpos_adr].copy()
                lo = self.model.jnt_range[self.arm_joint_ids, 0]
                hi = self.model.jnt_range[self.arm_joint_ids, 1]
                if np.any(q_arm < lo - 1e-6) or np.any(q_arm > hi + 1e-6):
                    return None
                # the velocity limit is linearised: confirm the gripper really clears table and wall
                return q_arm if self.clearance() >= 0.5 * self.cfg.collision_margin else None
            vel = mink.solve_ik(configuration=self.configuration, tasks=[self.frame_task, self.posture_task], dt=dt,
                                solver="daqp", damping=1e-3, limits=self.limits)
            self.configuration.integrate_inplace(vel, dt)
        return None

    def clearance(self) -> float:
        """Smallest gripper-to-table/wall distance [m] at the current IK configuration."""
        d = self.configuration.data
        return min((mujoco.mj_geomDistance(self.model, d, g1, g2, 0.1, None) for g1, g2 in self.pairs), default=1.0)

    def joint_path(self, q_start: np.ndarray, q_end: np.ndarray, min_tcp_z: float, n: int = 24) -> np.ndarray | None:
        """Straight joint-space path, or None if the TCP dips below ``min_tcp_z`` [m] or the gripper meets table/wall."""
        site = self.model.site(robot.TCP_SITE).id
        qs = np.linspace(q_start, q_end, n)
        for q in qs[1:-1]:
            self.configuration.update(self.full_q(q))
            if self.configuration.data.site_xpos[site][2] < min_tcp_z or self.clearance() < 0.0:
                return None
        return qs

    def solve_line(self, T_start: np.ndarray, T_end: np.ndarray, q_start: np.ndarray) -> np.ndarray | None:
        """Joint waypoints along the straight TCP line (positions linear, rotations slerp)."""
        dist = float(np.linalg.norm(T_end[:3, 3] - T_start[:3, 3]))
        n = max(2, int(math.ceil(dist / self.cfg.cartesian_step)) + 1)
        a, b = mink.SE3.from_matrix(T_start), mink.SE3.from_matrix(T_end)
        qs = [q_start]
        for s in np.linspace(0.0, 1.0, n)[1:]:
            q = self.solve(a.interpolate(b, float(s)).as_matrix(), qs[-1])
            if q is None or np.max(np.abs(q - qs[-1])) > 0.5:  # a jump means a branch switch
                return None
            qs.append(q)
        return np.array(qs)


# ----------------------------------------------------------------------------- planning
def grasp_candidates(pair: ObjectPair, n_samples: int) -> list[tuple[np.ndarray, float]]:
    """Every grasp times A's symmetry elements times the jaw's 180-degree turn: (T_a_tcp, width)."""
    out = []
    flip = make_pose(rot_z(math.pi))
    for grasp in pair.grasps:
        for S in pair.symmetry_a.elements(n_samples):
            base = make_pose(S) @ grasp.T_a_tcp
            out.append((base, grasp.width))
            out.append((base @ flip, grasp.width))
    return out


def _most_downward(pair: ObjectPair, T_world_a: np.ndarray) -> list[tuple[np.ndarray, float]]:
    """With a continuous symmetry, each grasp turned about the axis so its approach points straight down.

    Sampled turns miss it by up to half a step, and a learned pose's phase about the axis is
    arbitrary. Approach after turning by t about a: ``z_par + cos t z_perp + sin t (a x z_perp)``.
    """
    a = pair.symmetry_a.continuous_axis
    if a is None:
        return []
    a = np.asarray(a, float)
    R = T_world_a[:3, :3]
    down = np.array([0.0, 0.0, -1.0])
    out = []
    for grasp in pair.grasps:
        z = grasp.T_a_tcp[:3, 2]
        z_perp = z - (a @ z) * a
        A, B = float((R @ z_perp) @ down), float((R @ np.cross(a, z_perp)) @ down)
        S = make_pose(axis_angle_to_matrix(a, math.atan2(B, A)))
        out.append((S @ grasp.T_a_tcp, grasp.width))
        out.append((S @ grasp.T_a_tcp @ make_pose(rot_z(math.pi)), grasp.width))
    return out


def _offset(T: np.ndarray, delta_world: np.ndarray) -> np.ndarray:
    out = T.copy()
    out[:3, 3] = T[:3, 3] + delta_world
    return out


def _joint_duration(q: np.ndarray, cfg: PlannerConfig) -> float:
    """Duration [s] of a joint path under the speed cap; min-jerk peaks at 1.875x the mean speed."""
    travel = np.abs(np.diff(q, axis=0)).sum(axis=0)
    frac = np.max(travel / (cfg.transit_speed_fraction * robot.MAX_JOINT_SPEED))
    return max(0.5, 1.875 * float(frac))


def _line_duration(q: np.ndarray, dist: float, speed: float, cfg: PlannerConfig) -> float:
    """Duration [s] of a Cartesian segment: its TCP speed cap, or the joint speed cap if slower."""
    return max(0.4, 1.875 * dist / speed, _joint_duration(q, cfg))


def plan_assembly(task: TaskSpec, pair: ObjectPair, T_world_a_est: np.ndarray, T_world_b_est: np.ndarray,
                  q_start: np.ndarray, config: PlannerConfig | None = None) -> Plan:
    """The full pick-and-insert trajectory for estimated poses; raises PlanningError('unreachable') if none.

    After the grasp A is lifted straight up to a carry height at which A,
    whatever its orientation, clears B (from B's estimated pose) by
    ``carry_clearance``; it turns into its place orientation along a straight
    line at that height, comes down above B, and inserts along B's axis.
    """
    cfg = config or PlannerConfig()
    ik = IKSolver(task, cfg)
    down = np.array([0.0, 0.0, -1.0])
    ins_world = T_world_b_est[:3, :3] @ np.asarray(pair.insertion_axis, float)
    verts_a = np.asarray(pair.a.mesh.vertices)
    verts_b = np.asarray(pair.b.mesh.vertices) @ T_world_b_est[:3, :3].T + T_world_b_est[:3, 3]
    obstacle_top = float(verts_b[:, 2].max()) if task.mount == "table" else 0.0
    # A symmetric under S is the same object in frame T_world_a @ S: the pick uses one frame, the place
    # may use any other, so place orientations are sampled over A's symmetry independently of the pick
    place_turns = [make_pose(S) for S in pair.symmetry_a.elements(cfg.symmetry_samples)]
    cands = []
    for T_a_tcp, width in grasp_candidates(pair, cfg.symmetry_samples) + _most_downward(pair, T_world_a_est):
        T_grasp = T_world_a_est @ T_a_tcp
        pick_down = float(T_grasp[:3, 2] @ down)
        if pick_down < cfg.min_down_cos:
            continue
        for S in place_turns:
            T_place = T_world_b_est @ S @ T_a_tcp
            # prefer small wrist turns between pick and place, a vertical pick, and a place approached
            # from the robot's side (the approach axis pointing away from the base, as an arm reaches)
            turn = float(np.arccos(np.clip(T_grasp[:3, 0] @ T_place[:3, 0], -1, 1)))
            radial = np.array([T_place[0, 3], T_place[1, 3], 0.0])
            outward = float(T_place[:3, 2] @ radial / max(np.linalg.norm(radial), 1e-9))
            cost = turn - 2.0 * pick_down - 1.0 * outward
            cands.append((cost, T_a_tcp, width, T_grasp, T_place))
    if not cands:
        raise PlanningError("unreachable", "no grasp approaches A from above at its estimated pose")
    cands.sort(key=lambda c: c[0])  # stable: equal costs keep their generation order

    tried = 0
    for _, T_a_tcp, width, T_grasp, T_place in cands[: cfg.max_candidates]:
        tried += 1
        reach = float(np.linalg.norm(verts_a - T_a_tcp[:3, 3], axis=1).max())  # A's farthest point from the TCP [m]
        T_pre = _offset(T_grasp, -cfg.pre_grasp_distance * T_grasp[:3, 2])
        T_pre_ins = _offset(T_place, -cfg.pre_insert_distance * ins_world)
        z_carry = max(T_grasp[2, 3] + cfg.lift_height, obstacle_top + cfg.carry_clearance + reach, T_pre_ins[2, 3])
        T_lift = _offset(T_grasp, np.array([0.0, 0.0, z_carry - T_grasp[2, 3]]))
        T_carry = T_pre_ins.copy()
        T_carry[2, 3] = z_carry
        # the pads slide back along the part as the fingers open (2F-85 arc): the TCP follows them forward
        # during the release so they do not drag a seated part out of its place
        swing = robot.pad_depth_for_opening(width) - robot.pad_depth_for_opening(min(width + cfg.release_margin, 0.085))
        T_released = _offset(T_place, swing * T_place[:3, 2])
        T_retreat = _offset(T_released, -cfg.retreat_distance * T_place[:3, 2])
        q_pre = ik.solve(T_pre, q_start)
        if q_pre is None:
            continue
        # straight TCP lines, each seeded from the end of the previous one
        waypoints = [T_pre, T_grasp, T_lift, T_carry, T_pre_ins, T_place, T_released, T_retreat]
        lines: list[np.ndarray] = []
        for T0, T1 in zip(waypoints[:-1], waypoints[1:], strict=True):
            line = ik.solve_line(T0, T1, lines[-1][-1] if lines else q_pre)
            if line is None and T0 is T_lift:
                # the carry may turn A by 90 deg on the way; if the straight TCP line meets a wrist
                # singularity, go in joint space instead, kept high enough that A still clears B
                q_carry = ik.solve(T_carry, lines[-1][-1])
                if q_carry is not None:
                    line = ik.joint_path(lines[-1][-1], q_carry, z_carry - cfg.carry_clearance)
            if line is None:
                break
            lines.append(line)
        if len(lines) < len(waypoints) - 1:
            continue
        approach, lift, transit, descend, insert, release, retreat = lines
        g_open = robot.ctrl_for_opening(min(width + cfg.grasp_open_margin, 0.085))
        # release only a little wider than A: the 2F-85's pads swing back along the approach axis as they
        # open, and a wide opening drags a seated part out with them
        g_closed, g_release = robot.GRIPPER_CLOSED, robot.ctrl_for_opening(min(width + cfg.release_margin, 0.085))
        hold = lambda q: np.array([q, q])  # noqa: E731 - a two-point segment that stays put
        dist = lambda A, B: float(np.linalg.norm(A[:3, 3] - B[:3, 3]))  # noqa: E731
        to_pre = np.array([q_start, q_pre])
        turn = rotation_angle(T_lift[:3, :3].T @ T_carry[:3, :3])
        segs = [
            Segment("to_pre_grasp", to_pre, _joint_duration(to_pre, cfg), robot.GRIPPER_OPEN, g_open),
            Segment("approach", approach, _line_duration(approach, cfg.pre_grasp_distance, cfg.approach_speed, cfg), g_open, g_open),
            Segment("close", hold(approach[-1]), cfg.close_time, g_closed, g_closed),
            Segment("lift", lift, _line_duration(lift, dist(T_grasp, T_lift), cfg.approach_speed, cfg), g_closed, g_closed),
            Segment("transit", transit, max(_line_duration(transit, dist(T_lift, T_carry), cfg.transit_speed, cfg),
                                            1.875 * turn / cfg.turn_speed), g_closed, g_closed),
            Segment("descend", descend, _line_duration(descend, dist(T_carry, T_pre_ins), cfg.approach_speed, cfg), g_closed, g_closed),
            Segment("insert", insert, _line_duration(insert, cfg.pre_insert_distance, cfg.insert_speed, cfg), g_closed, g_closed),
            Segment("release", release, cfg.release_time, g_closed, g_release),
            Segment("retreat", retreat, _line_duration(retreat, cfg.retreat_distance, cfg.approach_speed, cfg), g_release, g_release),
        ]
        insertion = None
        if task.insertion.search_radius > 0:
            insertion = InsertionPlan(T_start=T_pre_ins, T_seat=T_place, axis=ins_world, radius=task.insertion.search_radius,
                                      pitch=task.insertion.search_pitch, ik=ik, release_swing=swing)
        return Plan(segments=segs, T_a_tcp=T_a_tcp, T_world_tcp_grasp=T_grasp, T_world_tcp_place=T_place,
                    grasp_width=width, candidates_tried=tried, insertion=insertion)
    raise PlanningError("unreachable", f"none of {tried} grasp candidates has a feasible IK path")
