"""Runs plan steps in physics: position-servo arm, gripper command, and the in-flight failure checks.

The :class:`Executor` is the :class:`~simassembly.control.arm.Arm` of a MuJoCo scene: control runs
every ``control_dt`` [s] (``nstep`` physics steps per tick, stepped inside MuJoCo so the loop stays
fast). It runs every step it is given, in order, and judges each phase as the step reports it
done. Failures end the run with a named reason instead of an exception:

* ``unstable``: NaN/Inf state or a MuJoCo warning (bad contact, solver blow-up);
* ``missed_grasp``: the pads closed on nothing (after CLOSE), or A did not rise with the LIFT;
* ``dropped``: A moved in the hand by more than ``drop_tolerance`` by the end of TRANSIT or DESCEND,
  or ``insert_drop_factor`` times that by the end of INSERT (judged against its pose in the hand
  after the lift).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..geometry import invert_pose
from ..sim.scene import Scene
from .insertion.base import InsertionOutcome
from .trajectory import Phase, Step, Unstable

# The execution's behaviour (insertion strategies, release, settling) as a version, part of every store key
# (eval/spec.py): bump it when a change moves any trial.
CONTROL_VERSION = 1

_UNSTABLE_WARNINGS = tuple(int(w) for w in (
    mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_CONTACTFULL, mujoco.mjtWarning.mjWARN_CNSTRFULL))


@dataclass(frozen=True)
class ExecutorConfig:
    control_dt: float = 0.01  # [s]
    min_grasp_gap: float = 0.002  # [m]: a closed gap below this means nothing is held
    lift_fraction: float = 0.5  # A must rise by this fraction of the TCP's rise
    drop_tolerance: float = 0.02  # [m] A's drift in the hand
    insert_drop_factor: float = 3.0  # contact during insertion may push A in the hand: only a gross loss is a drop


@dataclass
class ExecutionResult:
    failure: str | None
    detail: str = ""
    phases_done: list[Phase] = field(default_factory=list)
    sim_time: float = 0.0  # [s] simulated
    wall_time: float = 0.0  # [s]
    notes: list[object] = field(default_factory=list)  # what the steps found out, each rendered by str()

    @property
    def insertion(self) -> InsertionOutcome | None:
        """What the plan's guarded insertion did, when it ran one that got as far as an outcome."""
        return next((n for n in reversed(self.notes) if isinstance(n, InsertionOutcome)), None)


class _Monitors:
    """The failure checks, judged when a phase completes against the state when it began."""

    def __init__(self, ex: Executor) -> None:
        self.ex, self.scene, self.cfg = ex, ex.scene, ex.cfg
        self.T_tcp_a_held: np.ndarray | None = None  # A in the TCP frame after the lift
        self.z_a_start = self.z_tcp_start = 0.0  # [m] A's and the TCP's height when the phase began

    def phase_started(self) -> None:
        self.z_a_start = float(self.scene.data.xpos[self.scene.body_a][2])
        self.z_tcp_start = float(self.ex.tcp_pose()[2, 3])

    def phase_done(self, phase: Phase) -> tuple[str, str] | None:
        """(failure, detail) if ``phase`` ended in a failure, else None."""
        s, cfg = self.scene, self.cfg
        if phase is Phase.CLOSE:
            gap = s.robot_ids.pad_gap(s.model, s.data)
            if gap < cfg.min_grasp_gap:
                return "missed_grasp", f"pads closed to {gap * 1000:.1f} mm: nothing between them"
        elif phase is Phase.LIFT:
            rise = float(s.data.xpos[s.body_a][2]) - self.z_a_start
            tcp_rise = float(self.ex.tcp_pose()[2, 3]) - self.z_tcp_start
            if rise < cfg.lift_fraction * tcp_rise:
                return "missed_grasp", f"A rose {rise * 1000:.0f} mm of the TCP's {tcp_rise * 1000:.0f} mm"
            self.T_tcp_a_held = invert_pose(self.ex.tcp_pose()) @ s.pose_a()
        elif phase in (Phase.TRANSIT, Phase.DESCEND, Phase.INSERT) and self.T_tcp_a_held is not None:
            T_now = invert_pose(self.ex.tcp_pose()) @ s.pose_a()
            drift = float(np.linalg.norm(T_now[:3, 3] - self.T_tcp_a_held[:3, 3]))
            tol = cfg.drop_tolerance * (cfg.insert_drop_factor if phase is Phase.INSERT else 1.0)
            if drift > tol:
                return "dropped", f"A drifted {drift * 1000:.0f} mm in the hand during {phase.value}"
        return None


class Executor:
    """Drives a scene's robot (the :class:`~simassembly.control.arm.Arm` protocol) and runs plan steps.

    ``on_tick(scene)`` is called after every control tick (recording, test probes).
    """

    def __init__(self, scene: Scene, config: ExecutorConfig | None = None,
                 on_tick: Callable[[Scene], None] | None = None):
        self.scene = scene
        self.cfg = config or ExecutorConfig()
        self.nstep = max(1, int(round(self.cfg.control_dt / scene.model.opt.timestep)))
        self.on_tick = on_tick
        self.sim_time = 0.0  # [s] simulated by this executor
        self.q_target = scene.data.qpos[scene.robot_ids.arm_qpos_adr].copy()  # [rad] last arm target

    # ------------------------------------------------------------------ the Arm protocol
    @property
    def control_dt(self) -> float:
        return self.cfg.control_dt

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

    def tcp_pose(self) -> np.ndarray:
        """``T_world_tcp`` measured (forward kinematics of the joint state), 4x4 [m]."""
        d, sid = self.scene.data, self.scene.robot_ids.tcp_site
        T = np.eye(4)
        T[:3, :3] = d.site_xmat[sid].reshape(3, 3)
        T[:3, 3] = d.site_xpos[sid]
        return T

    def joint_positions(self) -> np.ndarray:
        """Measured arm joints (6,) [rad]."""
        return self.scene.data.qpos[self.scene.robot_ids.arm_qpos_adr].copy()

    @contextmanager
    def compliant(self, stiffness_scale: float) -> Iterator[None]:
        """Soften the arm servos (kp times ``stiffness_scale``, kv times its square root) inside the block,
        restoring them on exit whatever happens."""
        m, ids = self.scene.model, self.scene.robot_ids.arm_actuators
        gain = m.actuator_gainprm[ids, 0].copy()
        bias = m.actuator_biasprm[ids].copy()
        m.actuator_gainprm[ids, 0] = gain * stiffness_scale
        m.actuator_biasprm[ids, 1] = bias[:, 1] * stiffness_scale  # -kp
        m.actuator_biasprm[ids, 2] = bias[:, 2] * math.sqrt(stiffness_scale)  # -kv: keeps the damping ratio
        try:
            yield
        finally:
            m.actuator_gainprm[ids, 0] = gain
            m.actuator_biasprm[ids] = bias

    # ------------------------------------------------------------------ running
    def hold(self, duration: float, gripper: float | None = None) -> str | None:
        """Keep the arm at its last targets for ``duration`` [s]; returns a reason when unstable."""
        s = self.scene
        q = self.q_target.copy()
        g = float(s.data.ctrl[s.robot_ids.gripper_actuator]) if gripper is None else gripper
        for _ in range(max(1, int(math.ceil(duration / self.cfg.control_dt)))):
            bad = self.step(q, g)
            if bad:
                return bad
        return None

    def execute(self, steps: Iterable[Step]) -> ExecutionResult:
        """Run every step in order, judging each phase as it completes; stops at the first failure."""
        t0 = time.perf_counter()
        res = ExecutionResult(failure=None)
        watch = _Monitors(self)
        for step in steps:
            watch.phase_started()
            phases = step.run(self, res.notes)
            try:
                for phase in phases:
                    failed = watch.phase_done(phase)
                    if failed is not None:
                        phases.close()
                        return self._finish(res, *failed, t0)
                    res.phases_done.append(phase)
                    watch.phase_started()
            except Unstable as exc:
                return self._finish(res, "unstable", str(exc), t0)
        return self._finish(res, None, "", t0)

    def _finish(self, res: ExecutionResult, failure: str | None, detail: str, t0: float) -> ExecutionResult:
        res.failure, res.detail = failure, detail
        res.sim_time = self.sim_time
        res.wall_time = time.perf_counter() - t0
        return res
