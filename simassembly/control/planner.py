"""Grasp choice and the grasp-and-place trajectory, solved with mink IK (:mod:`.ik`).

From the policy's poses (``docs/design.md``): a grasp frame ``g`` given in A's
canonical frame is at ``T_world_a_est @ g`` now and must end at
``T_world_b_est @ g``. Candidates are A's grasps, their symmetric equivalents
(A's symmetry group) and the parallel jaw's 180-degree turn; a candidate is
kept when every waypoint solves (top-down approach at the pick, within joint
limits, gripper clear of table and wall). Candidates are tried in order of
preference (a small wrist turn between pick and place, a vertical pick, a place
approached from the robot's side) and the first that solves wins.

Waypoints: pre-grasp -> grasp -> close -> lift -> transit -> pre-insert (offset
against B's insertion axis) -> slow insert -> release -> retreat. Straight-line
segments (approach, lift, insert, retreat) are solved every ``IKConfig.cartesian_step``
and seeded from the previous solution, so the wrist never flips mid-segment.

The plan is a list of steps, one :class:`~.trajectory.Segment` per phase; for tasks with a search
insertion the last three (insert, release, retreat) are one :class:`~.insertion.GuardedInsertion`,
which follows them in closed loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import PlanningError
from ..families.base import ObjectPair
from ..geometry import axis_angle_to_matrix, make_pose, rot_z, rotation_angle
from ..hardware import GRIPPER_MAX_OPENING, PAD_HALF_LENGTH, PAD_HALF_WIDTH
from ..sim import robot
from ..tasks import TaskSpec
from .ik import IKConfig, IKSolver
from .insertion import GuardedInsertion, SearchConfig
from .trajectory import MIN_JERK_PEAK_TO_MEAN, Phase, Segment, Step

# The planner's behaviour as a version, part of every store key (eval/spec.py): bump it when a change moves any
# trial, so stored trials of the old planner are never mixed with new ones.
PLANNER_VERSION = 1

__all__ = ["IKSolver", "Plan", "PlannerConfig", "grasp_candidates", "plan_assembly"]


@dataclass(frozen=True)
class PlannerConfig:
    """Waypoint offsets, speed caps and candidate preferences of :func:`plan_assembly`."""

    pre_grasp_distance: float = 0.08  # [m] above the grasp along its approach axis
    lift_height: float = 0.15  # [m] least rise of the lift (more if A must clear B)
    pre_insert_distance: float = 0.07  # [m] back from the seat along B's insertion axis
    retreat_distance: float = 0.10  # [m] back along the approach axis after the release
    approach_speed: float = 0.10  # [m/s] peak TCP speed on approach, lift, descent and retreat
    insert_speed: float = 0.03  # [m/s] peak TCP speed inserting
    transit_speed_fraction: float = 0.5  # peak joint speed, as a fraction of the UR5e's max
    transit_speed: float = 0.25  # [m/s] peak TCP speed while carrying
    turn_speed: float = 1.0  # [rad/s] peak TCP turn rate while carrying
    carry_clearance: float = 0.03  # [m] A above B's top while carrying
    grasp_open_margin: float = 0.025  # [m] pads open to grasp width + this before closing
    release_margin: float = 0.012  # [m] pads open to grasp width + this to release
    close_time: float = 0.8  # [s]
    release_time: float = 0.6  # [s]
    min_down_cos: float = 0.5  # pick approach within 60 deg of straight down
    symmetry_samples: int = 16  # samples about a continuous symmetry axis
    max_candidates: int = 16  # grasp candidates tried, best first
    vertical_pick_weight: float = 2.0  # candidate cost per unit of the pick approach's cosine to straight down
    outward_place_weight: float = 1.0  # candidate cost per unit of the place approach's cosine to "away from the base"
    min_joint_duration: float = 0.5  # [s] shortest joint-space segment
    min_line_duration: float = 0.4  # [s] shortest Cartesian segment
    seek_finger_margin: float = 0.012  # [m] the fingers' bodies beyond the pads' faces and tips (a seek keeps them off B)
    seek_clearance: float = 0.004  # [m] the fingers stay this far from B's estimated surface at the end of a seek
    ik: IKConfig = IKConfig()  # every IK gain, tolerance and limit
    search: SearchConfig = SearchConfig()  # the guarded insertion, for tasks with a search radius


@dataclass
class Plan:
    """The pick-and-insert for one pair of pose estimates: its steps and the grasp they use."""

    steps: list[Step]  # run in order by the executor
    T_a_tcp: np.ndarray  # the chosen grasp in A's canonical frame, 4x4 [m]
    T_world_tcp_grasp: np.ndarray  # the TCP at the grasp (from A's estimated pose), 4x4 [m]
    T_world_tcp_place: np.ndarray  # the TCP with A seated (from B's estimated pose), 4x4 [m]
    grasp_width: float  # [m] A's width between the pads
    candidates_tried: int
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        """Planned duration [s] (a search insertion takes what it needs on top)."""
        return float(sum(s.duration for s in self.steps))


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


def fingers_free_travel(T_world_tcp: np.ndarray, width: float, direction: np.ndarray, points_world: np.ndarray,
                        margin: float) -> float:
    """How far [m] the gripper at ``T_world_tcp`` (pads ``width`` [m] apart) can move along the unit world
    ``direction`` before its fingers meet any of ``points_world`` (N,3) [m]; inf when none is in the way.

    The fingers are a box in the TCP frame: the pads (``PAD_HALF_WIDTH`` across, ``PAD_HALF_LENGTH`` along the
    approach) and ``margin`` of finger body round them, back to the wrist. Each point is a ray against the box
    (slab test): the travel is the smallest entry distance."""
    if len(points_world) == 0:
        return math.inf
    R, p = T_world_tcp[:3, :3], T_world_tcp[:3, 3]
    lo = np.array([-PAD_HALF_WIDTH - margin, -0.5 * width - margin, -0.15])
    hi = np.array([PAD_HALF_WIDTH + margin, 0.5 * width + margin, PAD_HALF_LENGTH + margin])
    origin = (points_world - p) @ R  # the points in the TCP frame; the gripper moving by +d is a point moving by -d
    ray = -(R.T @ np.asarray(direction, float))
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - origin) / ray, (hi - origin) / ray
    inside_slab = (origin >= lo) & (origin <= hi)
    parallel = np.abs(ray) < 1e-12
    t_near = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
    t_far = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
    enter, leave = t_near.max(axis=1), t_far.min(axis=1)
    hit = (enter <= leave) & (leave >= 0)
    return float(np.maximum(enter[hit], 0.0).min()) if hit.any() else math.inf


def leading_point_in_tcp(verts_a: np.ndarray, T_a_tcp: np.ndarray, T_world_tcp_place: np.ndarray,
                         insertion_world: np.ndarray, band: float = 0.001) -> np.ndarray:
    """Where A's leading end (the centroid of its vertices within ``band`` [m] of the farthest along the unit
    world ``insertion_world``) is in the TCP frame [m], A held by the grasp ``T_a_tcp`` as at ``T_world_tcp_place``:
    the point A enters B by, about which a jammed insertion turns A (``GuardedInsertion.tip_in_tcp``)."""
    T_tcp_a = np.linalg.inv(T_a_tcp)
    pts = np.asarray(verts_a, float) @ T_tcp_a[:3, :3].T + T_tcp_a[:3, 3]  # A's vertices in the TCP frame
    lead = pts @ (T_world_tcp_place[:3, :3].T @ np.asarray(insertion_world, float))
    return pts[lead >= lead.max() - band].mean(axis=0)


def _offset(T: np.ndarray, delta_world: np.ndarray) -> np.ndarray:
    """``T`` (4x4) moved by ``delta_world`` [m], its rotation kept."""
    out = T.copy()
    out[:3, 3] = T[:3, 3] + delta_world
    return out


def _joint_duration(q: np.ndarray, cfg: PlannerConfig) -> float:
    """Duration [s] of a joint path ``q`` (K,6) [rad] under the joint speed cap (min-jerk: the peak speed counts)."""
    travel = np.abs(np.diff(q, axis=0)).sum(axis=0)
    frac = np.max(travel / (cfg.transit_speed_fraction * robot.MAX_JOINT_SPEED))
    return max(cfg.min_joint_duration, MIN_JERK_PEAK_TO_MEAN * float(frac))


def _line_duration(q: np.ndarray, dist: float, speed: float, cfg: PlannerConfig) -> float:
    """Duration [s] of a Cartesian segment of ``dist`` [m]: its TCP speed cap ``speed`` [m/s], or the joint
    speed cap if slower."""
    return max(cfg.min_line_duration, MIN_JERK_PEAK_TO_MEAN * dist / speed, _joint_duration(q, cfg))


def plan_assembly(task: TaskSpec, pair: ObjectPair, T_world_a_est: np.ndarray, T_world_b_est: np.ndarray,
                  q_start: np.ndarray, config: PlannerConfig | None = None) -> Plan:
    """The full pick-and-insert trajectory for estimated poses, planned as given (the trial's ``refine`` stage,
    ``tasks/refinement.py``, comes first); raises PlanningError('unreachable') if none.

    After the grasp A is lifted straight up to a carry height at which A,
    whatever its orientation, clears B (from B's estimated pose) by
    ``carry_clearance``; it turns into its place orientation along a straight
    line at that height, comes down above B, and inserts along B's axis.
    """
    cfg = config or PlannerConfig()
    ik = IKSolver(task, cfg.ik)
    cands = _ranked_candidates(pair, T_world_a_est, T_world_b_est, cfg)
    ins_world = T_world_b_est[:3, :3] @ np.asarray(pair.insertion_axis, float)
    verts_b = np.asarray(pair.b.mesh.vertices) @ T_world_b_est[:3, :3].T + T_world_b_est[:3, 3]
    obstacle_top = float(verts_b[:, 2].max()) if task.mount == "table" else 0.0
    tried = 0
    for _, T_a_tcp, width, T_grasp, T_place in cands[: cfg.max_candidates]:
        tried += 1
        way = _Waypoints.of(pair, T_a_tcp, width, T_grasp, T_place, ins_world, obstacle_top, cfg)
        lines = way.solve(ik, q_start, cfg)
        if lines is None:
            continue
        steps = _steps(task, pair, lines, way, T_a_tcp, width, ins_world, verts_b, ik, cfg)
        return Plan(steps=steps, T_a_tcp=T_a_tcp, T_world_tcp_grasp=T_grasp, T_world_tcp_place=T_place,
                    grasp_width=width, candidates_tried=tried)
    raise PlanningError("unreachable", f"none of {tried} grasp candidates has a feasible IK path")


def _ranked_candidates(pair: ObjectPair, T_world_a_est: np.ndarray, T_world_b_est: np.ndarray,
                       cfg: PlannerConfig) -> list[tuple[float, np.ndarray, float, np.ndarray, np.ndarray]]:
    """(cost, T_a_tcp, width, T_world_tcp_grasp, T_world_tcp_place) of every grasp and place turn, cheapest first."""
    down = np.array([0.0, 0.0, -1.0])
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
            cost = turn - cfg.vertical_pick_weight * pick_down - cfg.outward_place_weight * outward
            cands.append((cost, T_a_tcp, width, T_grasp, T_place))
    if not cands:
        raise PlanningError("unreachable", "no grasp approaches A from above at its estimated pose")
    cands.sort(key=lambda c: c[0])  # stable: equal costs keep their generation order
    return cands


@dataclass(frozen=True)
class _Waypoints:
    """The TCP poses of one candidate, 4x4 [m]: pre-grasp, grasp, lift, carry, pre-insert, place, released, retreat."""

    poses: tuple[np.ndarray, ...]
    z_carry: float  # [m] the carry height
    release_width: float  # [m] the pads' opening at the release
    swing: float  # [m] the TCP follows the pads forward by this while they open

    @classmethod
    def of(cls, pair: ObjectPair, T_a_tcp: np.ndarray, width: float, T_grasp: np.ndarray, T_place: np.ndarray,
           ins_world: np.ndarray, obstacle_top: float, cfg: PlannerConfig) -> _Waypoints:
        verts_a = np.asarray(pair.a.mesh.vertices)
        reach = float(np.linalg.norm(verts_a - T_a_tcp[:3, 3], axis=1).max())  # A's farthest point from the TCP [m]
        T_pre = _offset(T_grasp, -cfg.pre_grasp_distance * T_grasp[:3, 2])
        T_pre_ins = _offset(T_place, -cfg.pre_insert_distance * ins_world)
        z_carry = max(T_grasp[2, 3] + cfg.lift_height, obstacle_top + cfg.carry_clearance + reach, T_pre_ins[2, 3])
        T_lift = _offset(T_grasp, np.array([0.0, 0.0, z_carry - T_grasp[2, 3]]))
        T_carry = T_pre_ins.copy()
        T_carry[2, 3] = z_carry
        # the pads slide back along the part as the fingers open (2F-85 arc): release only a little wider
        # than A, and the TCP follows the pads forward by the swing so they do not drag a seated part out
        release_width = min(width + cfg.release_margin, GRIPPER_MAX_OPENING)  # [m]
        swing = robot.pad_depth_for_opening(width) - robot.pad_depth_for_opening(release_width)
        T_released = _offset(T_place, swing * T_place[:3, 2])
        T_retreat = _offset(T_released, -cfg.retreat_distance * T_place[:3, 2])
        return cls((T_pre, T_grasp, T_lift, T_carry, T_pre_ins, T_place, T_released, T_retreat), z_carry, release_width, swing)

    def solve(self, ik: IKSolver, q_start: np.ndarray, cfg: PlannerConfig) -> list[np.ndarray] | None:
        """Joint paths of the straight TCP lines between the waypoints, each seeded from the end of the last
        (the first from the pre-grasp's solution); None when one does not solve."""
        T_pre, _, T_lift, T_carry = self.poses[:4]
        q_pre = ik.solve(T_pre, q_start)
        if q_pre is None:
            return None
        lines: list[np.ndarray] = []
        for T0, T1 in zip(self.poses[:-1], self.poses[1:], strict=True):
            line = ik.solve_line(T0, T1, lines[-1][-1] if lines else q_pre)
            if line is None and T0 is T_lift:
                # the carry may turn A by 90 deg on the way; if the straight TCP line meets a wrist
                # singularity, go in joint space instead, kept high enough that A still clears B
                q_carry = ik.solve(T_carry, lines[-1][-1])
                if q_carry is not None:
                    line = ik.joint_path(lines[-1][-1], q_carry, self.z_carry - cfg.carry_clearance)
            if line is None:
                return None
            lines.append(line)
        return [np.array([q_start, q_pre]), *lines]


def _steps(task: TaskSpec, pair: ObjectPair, lines: list[np.ndarray], way: _Waypoints, T_a_tcp: np.ndarray, width: float,
           ins_world: np.ndarray, verts_b: np.ndarray, ik: IKSolver, cfg: PlannerConfig) -> list[Step]:
    """The plan's steps along solved ``lines`` (to the pre-grasp, then one per waypoint pair)."""
    to_pre, approach, lift, transit, descend, insert, release, retreat = lines
    T_pre, T_grasp, T_lift, T_carry, T_pre_ins, T_place, _, _ = way.poses
    g_open = robot.ctrl_for_opening(min(width + cfg.grasp_open_margin, GRIPPER_MAX_OPENING))
    g_closed, g_release = robot.GRIPPER_CLOSED, robot.ctrl_for_opening(way.release_width)
    hold = lambda q: np.array([q, q])  # noqa: E731 - a two-point segment that stays put
    dist = lambda A, B: float(np.linalg.norm(A[:3, 3] - B[:3, 3]))  # noqa: E731
    turn = rotation_angle(T_lift[:3, :3].T @ T_carry[:3, :3])
    steps: list[Step] = [
        Segment(Phase.TO_PRE_GRASP, to_pre, _joint_duration(to_pre, cfg), robot.GRIPPER_OPEN, g_open),
        Segment(Phase.APPROACH, approach, _line_duration(approach, cfg.pre_grasp_distance, cfg.approach_speed, cfg), g_open, g_open),
        Segment(Phase.CLOSE, hold(approach[-1]), cfg.close_time, g_closed, g_closed),
        Segment(Phase.LIFT, lift, _line_duration(lift, dist(T_grasp, T_lift), cfg.approach_speed, cfg), g_closed, g_closed),
        Segment(Phase.TRANSIT, transit, max(_line_duration(transit, dist(T_lift, T_carry), cfg.transit_speed, cfg),
                                            MIN_JERK_PEAK_TO_MEAN * turn / cfg.turn_speed), g_closed, g_closed),
        Segment(Phase.DESCEND, descend, _line_duration(descend, dist(T_carry, T_pre_ins), cfg.approach_speed, cfg),
                g_closed, g_closed),
    ]
    seg_insert = Segment(Phase.INSERT, insert, _line_duration(insert, cfg.pre_insert_distance, cfg.insert_speed, cfg),
                         g_closed, g_closed)
    seg_release = Segment(Phase.RELEASE, release, cfg.release_time, g_closed, g_release)
    seg_retreat = Segment(Phase.RETREAT, retreat, _line_duration(retreat, cfg.retreat_distance, cfg.approach_speed, cfg),
                          g_release, g_release)
    if not task.insertion.guarded:
        return [*steps, seg_insert, seg_release, seg_retreat]
    # the fit or the seat's depth is finer than the pose error: feel for it instead of trusting the line;
    # a seek past the seat goes no farther than the fingers clear B (from B's estimated pose)
    seek = task.insertion.seek_depth
    if seek > 0:
        free = fingers_free_travel(T_place, width, ins_world, verts_b, cfg.seek_finger_margin)
        seek = max(0.0, min(seek, free - cfg.seek_clearance))
    verts_a = np.asarray(pair.a.mesh.vertices)
    return [*steps, GuardedInsertion(insert=seg_insert, release=seg_release, retreat=seg_retreat,
                                     T_world_tcp_start=T_pre_ins, T_world_tcp_seat=T_place, axis=ins_world,
                                     radius=task.insertion.search_radius, pitch=task.insertion.search_pitch, ik=ik,
                                     retreat_distance=cfg.retreat_distance, release_swing=way.swing, config=cfg.search,
                                     pattern=task.insertion.search_pattern, seek_depth=seek,
                                     tip_in_tcp=leading_point_in_tcp(verts_a, T_a_tcp, T_place, ins_world))]
