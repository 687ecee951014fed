"""Tracks a plan in physics: position-servo arm, gripper command, and the in-flight failure checks.

Control runs every ``control_dt`` [s] (``nstep`` physics steps per tick, stepped
inside MuJoCo so the loop stays fast). Failures end the trial with a named
reason instead of an exception:

* ``unstable``: NaN/Inf state or a MuJoCo warning (bad contact, solver blow-up);
* ``missed_grasp``: the pads closed on nothing, or A did not rise with the lift;
* ``dropped``: A moved in the hand by more than ``drop_tolerance`` during the
  transit or insertion (judged against its pose in the hand after the lift).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..geometry import invert_pose
from ..sim.scene import Scene
from .insertion import guarded_insert
from .planner import Plan, Segment

_UNSTABLE_WARNINGS = tuple(int(w) for w in (
    mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_CONTACTFULL, mujoco.mjtWarning.mjWARN_CNSTRFULL))


@dataclass(frozen=True)
class ExecutorConfig:
    control_dt: float = 0.01  # [s]
    min_grasp_gap: float = 0.002  # [m]: a closed gap below this means nothing is held
    lift_fraction: float = 0.5  # A must rise by this fraction of the TCP's rise
    drop_tolerance: float = 0.02  # [m] A's drift in the hand


@dataclass
class ExecutionResult:
    failure: str | None
    detail: str = ""
    phases_done: list[str] = field(default_factory=list)
    sim_time: float = 0.0  # [s] simulated
    wall_time: float = 0.0  # [s]
    notes: list[str] = field(default_factory=list)  # e.g. what a search insertion did


def min_jerk(s: np.ndarray | float) -> np.ndarray | float:
    """Min-jerk time scaling 10s^3 - 15s^4 + 6s^5 on [0, 1]."""
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def min_jerk_rate(s: float) -> float:
    """d/ds of :func:`min_jerk`."""
    return 30.0 * s * s * (1.0 - s) ** 2


def segment_setpoint(seg: Segment, t: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Arm joint target [rad], its velocity [rad/s] and the gripper ctrl at time ``t`` [s] into a segment."""
    x = min(max(t / seg.duration, 0.0), 1.0)
    s = float(min_jerk(x))
    k = len(seg.q) - 1
    u = s * k
    i = min(int(u), k - 1)
    dq = seg.q[i + 1] - seg.q[i]
    q = seg.q[i] + (u - i) * dq
    qd = dq * k * min_jerk_rate(x) / seg.duration
    return q, qd, seg.gripper_start + s * (seg.gripper_end - seg.gripper_start)


class Executor:
    def __init__(self, scene: Scene, config: ExecutorConfig | None = None,
                 on_tick: Callable[[Scene], None] | None = None):
        self.scene = scene
        self.cfg = config or ExecutorConfig()
        self.nstep = max(1, int(round(self.cfg.control_dt / scene.model.opt.timestep)))
        self.on_tick = on_tick
        self.sim_time = 0.0
        self.q_target = scene.data.qpos[scene.robot_ids.arm_qpos_adr].copy()  # [rad] last arm target

    # ------------------------------------------------------------------ stepping
    def _unstable(self) -> str | None:
        d = self.scene.data
        # a sum is NaN/Inf iff some entry is, and is much cheaper than isfinite().all() per tick
        if not math.isfinite(float(d.qpos.sum()) + float(d.qvel.sum())):
            return "NaN or Inf in the state"
        for w in _UNSTABLE_WARNINGS:
            if d.warning[w].number > 0:
                return f"MuJoCo warning {mujoco.mjtWarning(w).name}"
        return None

    def step(self, q_arm: np.ndarray, gripper: float, qd_arm: np.ndarray | None = None) -> str | None:
        """One control tick towards ``q_arm`` [rad] moving at ``qd_arm`` [rad/s]; returns a reason when unstable."""
        s = self.scene
        s.data.ctrl[s.robot_ids.arm_actuators] = s.robot_ids.servo_ctrl(s.model, q_arm, qd_arm)
        self.q_target = q_arm
        s.data.ctrl[s.robot_ids.gripper_actuator] = gripper
        mujoco.mj_step(s.model, s.data, nstep=self.nstep)
        self.sim_time += self.nstep * s.model.opt.timestep
        if self.on_tick is not None:
            self.on_tick(s)
        return self._unstable()

    def hold(self, duration: float, gripper: float | None = None) -> str | None:
        """Keep the arm at its current targets for ``duration`` [s]."""
        s = self.scene
        q = self.q_target.copy()
        g = float(s.data.ctrl[s.robot_ids.gripper_actuator]) if gripper is None else gripper
        for _ in range(max(1, int(math.ceil(duration / self.cfg.control_dt)))):
            bad = self.step(q, g)
            if bad:
                return bad
        return None

    def run_segment(self, seg: Segment) -> str | None:
        n = max(1, int(math.ceil(seg.duration / self.cfg.control_dt)))
        for k in range(1, n + 1):
            q, qd, g = segment_setpoint(seg, k * self.cfg.control_dt)
            bad = self.step(q, g, qd)
            if bad:
                return bad
        return None

    # ------------------------------------------------------------------ the plan
    def tcp_pose(self) -> np.ndarray:
        """The TCP's measured pose in the world (forward kinematics of the joint state), 4x4 [m]."""
        d, sid = self.scene.data, self.scene.robot_ids.tcp_site
        T = np.eye(4)
        T[:3, :3] = d.site_xmat[sid].reshape(3, 3)
        T[:3, 3] = d.site_xpos[sid]
        return T

    def execute(self, plan: Plan) -> ExecutionResult:
        t0 = time.perf_counter()
        s = self.scene
        res = ExecutionResult(failure=None)
        T_tcp_a_held: np.ndarray | None = None
        z_before = 0.0
        tcp_z_before = 0.0
        q_rest: np.ndarray | None = None  # where a search insertion left the arm (the plan's later q no longer apply)
        for seg in plan.segments:
            if seg.name == "lift":
                z_before, tcp_z_before = float(s.data.xpos[s.body_a][2]), float(self.tcp_pose()[2, 3])
            if q_rest is not None and seg.name == "retreat":
                seg = self._rebased(seg, q_rest, plan)
            if seg.name == "release" and plan.insertion is not None:
                res.phases_done.append(seg.name)  # the search insertion released A itself
                continue
            if seg.name == "insert" and plan.insertion is not None:
                release = next(x for x in plan.segments if x.name == "release")
                out = guarded_insert(self, seg, plan.insertion, release)
                bad, q_rest = out.unstable, out.q_end
                res.notes.append(f"insertion: {out.note}")
            else:
                bad = self.run_segment(seg)
            if bad:
                return self._finish(res, "unstable", f"{bad} during {seg.name}", t0)
            if seg.name == "close":
                gap = s.robot_ids.pad_gap(s.model, s.data)
                if gap < self.cfg.min_grasp_gap:
                    return self._finish(res, "missed_grasp", f"pads closed to {gap * 1000:.1f} mm: nothing between them", t0)
            elif seg.name == "lift":
                rise = float(s.data.xpos[s.body_a][2]) - z_before
                tcp_rise = float(self.tcp_pose()[2, 3]) - tcp_z_before
                if rise < self.cfg.lift_fraction * tcp_rise:
                    return self._finish(res, "missed_grasp", f"A rose {rise * 1000:.0f} mm of the TCP's {tcp_rise * 1000:.0f} mm", t0)
                T_tcp_a_held = invert_pose(self.tcp_pose()) @ s.pose_a()
            elif seg.name in ("transit", "descend", "insert") and T_tcp_a_held is not None:
                T_now = invert_pose(self.tcp_pose()) @ s.pose_a()
                drift = float(np.linalg.norm(T_now[:3, 3] - T_tcp_a_held[:3, 3]))
                # during insertion contact may push A in the hand; only a gross loss is a drop
                tol = self.cfg.drop_tolerance if seg.name != "insert" else 3 * self.cfg.drop_tolerance
                if drift > tol:
                    return self._finish(res, "dropped", f"A drifted {drift * 1000:.0f} mm in the hand during {seg.name}", t0)
            res.phases_done.append(seg.name)
        return self._finish(res, None, "", t0)

    def _rebased(self, seg: Segment, q_rest: np.ndarray, plan: Plan) -> Segment:
        """``retreat`` starting where the search insertion left the arm (a hold if no line solves)."""
        if seg.name == "retreat":
            T_now = self.tcp_pose()
            T_back = T_now.copy()
            T_back[:3, 3] -= 0.10 * T_now[:3, 2]  # back out along the approach, as the planned retreat does
            line = plan.insertion.ik.solve_line(T_now, T_back, q_rest)
            if line is not None:
                return Segment(seg.name, line, seg.duration, seg.gripper_start, seg.gripper_end)
        return Segment(seg.name, np.array([q_rest, q_rest]), seg.duration, seg.gripper_start, seg.gripper_end)

    def _finish(self, res: ExecutionResult, failure: str | None, detail: str, t0: float) -> ExecutionResult:
        res.failure, res.detail = failure, detail
        res.sim_time = self.sim_time
        res.wall_time = time.perf_counter() - t0
        return res
