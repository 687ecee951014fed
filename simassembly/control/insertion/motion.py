"""The motions every insertion strategy is made of, on one arm: guarded straight moves, pushes home, turns,
and the release. Sensing is the arm's own (joint encoders, forward kinematics); nothing here reads simulator
state about A or B.

Distances [m], speeds [m/s], times [s], angles [rad].
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ...geometry import axis_angle_to_matrix, perpendicular_basis
from ..arm import Arm
from ..ik import IKSolver
from ..trajectory import Segment, min_jerk, segment_setpoint
from .config import SearchConfig

#: ``stop(commanded depth along the axis [m])`` -> a reason to end a move early, or None.
StopTest = Callable[[float], str | None]


def archimedean_step(theta: float, r: float, arc: float, pitch: float) -> tuple[float, float]:
    """One step of about ``arc`` [m] along an Archimedean spiral ``pitch`` [m] between turns, from angle ``theta``
    [rad] at radius ``r`` [m] (near the centre the step is taken at half a pitch); the new (theta, r)."""
    theta = theta + arc / max(r, 0.5 * pitch)
    return theta, pitch * theta / (2.0 * math.pi)


@dataclass(frozen=True)
class Move:
    """How one motion ended."""

    unstable: str | None  # why physics blew up, or None
    stopped: str | None = None  # why it ended early ("contact", "stall", "ik"), None when it went all the way
    q: np.ndarray | None = None  # the arm command [rad] it ended at


@dataclass
class InsertionMotion:
    """One arm's compliant moves about the planned insertion line.

    ``T_world_tcp_seat`` is the TCP at the estimated seat, ``axis`` the unit insertion direction (world),
    ``gripper`` the ctrl held while A is in the hand, ``tip_in_tcp`` A's leading point in the TCP frame [m]
    (None: no pivot about it)."""

    arm: Arm
    ik: IKSolver
    cfg: SearchConfig
    axis: np.ndarray
    T_world_tcp_seat: np.ndarray
    gripper: float
    tip_in_tcp: np.ndarray | None = None

    @property
    def seat_depth(self) -> float:
        """The estimated seat's depth [m] along the axis."""
        return float(self.axis @ self.T_world_tcp_seat[:3, 3])

    def tcp(self) -> np.ndarray:
        """The TCP's measured position (3,) [m]."""
        return self.arm.tcp_pose()[:3, 3]

    def depth(self) -> float:
        """The TCP's measured depth [m] along the axis."""
        return float(self.axis @ self.tcp())

    def normals(self) -> tuple[np.ndarray, np.ndarray]:
        """Two unit directions normal to the axis, the plane a search moves in."""
        return perpendicular_basis(self.axis, helper=np.array([0.0, 0.0, 1.0]), fallback=np.array([1.0, 0.0, 0.0]))

    def touched(self, cmd_axial: float) -> str | None:
        """The guard: the TCP lags its command along the axis by ``contact_lag``: A has met something."""
        return "contact" if cmd_axial - self.depth() > self.cfg.contact_lag else None

    def stalled(self, cmd_axial: float) -> str | None:
        """A push's end: the TCP lags its command by ``stall_lag``."""
        return "stall" if cmd_axial - self.depth() > self.cfg.stall_lag else None

    def follow(self, seg: Segment, guard: bool, depth_from: float) -> tuple[str | None, np.ndarray | None]:
        """Track the planned segment tick by tick; with ``guard``, stop where the TCP lags its min-jerk command
        (from ``depth_from`` to the seat along the axis) by ``contact_lag``. Returns (unstable, contact point)."""
        arm, dt, g = self.arm, self.arm.control_dt, self.gripper
        a_seat = self.seat_depth
        for k in range(1, max(1, int(math.ceil(seg.duration / dt))) + 1):
            q, qd, _ = segment_setpoint(seg, k * dt)
            bad = arm.step(q, g, qd)
            if bad:
                return bad, None
            if guard:
                cmd_axial = depth_from + float(min_jerk(min(k * dt / seg.duration, 1.0))) * (a_seat - depth_from)
                if cmd_axial - self.depth() > self.cfg.contact_lag:
                    return None, self.tcp()
        return None, None

    def drive(self, T_goal: np.ndarray, q_from: np.ndarray, speed: float, stop: StopTest) -> Move:
        """Move the TCP on a straight line to ``T_goal`` (4x4) at ``speed``, IK every ``ik_every`` ticks with the
        joints interpolated between; ``stop`` may end it early."""
        arm, cfg, g = self.arm, self.cfg, self.gripper
        p0 = self.tcp()
        n = max(1, int(math.ceil(float(np.linalg.norm(T_goal[:3, 3] - p0)) / (speed * arm.control_dt * cfg.ik_every))))
        q_a = q_from
        for i in range(1, n + 1):
            T = T_goal.copy()
            T[:3, 3] = p0 + (i / n) * (T_goal[:3, 3] - p0)
            q_b = self.ik.solve(T, q_a)
            if q_b is None:
                return Move(None, "ik", q_a)
            for j in range(1, cfg.ik_every + 1):
                q = q_a + (j / cfg.ik_every) * (q_b - q_a)
                bad = arm.step(q, g)
                if bad:
                    return Move(bad, None, q)
                why = stop(float(self.axis @ (p0 + (i - 1 + j / cfg.ik_every) / n * (T_goal[:3, 3] - p0))))
                if why:
                    return Move(None, why, q)
            q_a = q_b
        return Move(None, None, q_a)

    def push_home(self, R_world_tcp: np.ndarray, q_from: np.ndarray) -> Move:
        """With the TCP turned to ``R_world_tcp``, push along the axis to ``overshoot`` past the estimated seat,
        stopping when the TCP stalls."""
        T = np.eye(4)
        T[:3, :3] = R_world_tcp
        T[:3, 3] = self.tcp() + (self.seat_depth + self.cfg.overshoot - self.depth()) * self.axis
        return self.drive(T, q_from, self.cfg.push_speed, self.stalled)

    def turn_then_push(self, T_world_tcp: np.ndarray) -> Move:
        """Go to the TCP pose ``T_world_tcp`` (a turn) over ``press_time``, then push home along the axis."""
        arm = self.arm
        q0 = arm.joint_positions()
        q1 = self.ik.solve(T_world_tcp, q0)
        if q1 is None:
            return Move(None, "ik", q0)
        n = max(1, int(round(self.cfg.press_time / arm.control_dt)))
        for k in range(1, n + 1):
            bad = arm.step(q0 + (k / n) * (q1 - q0), self.gripper)
            if bad:
                return Move(bad)
        return self.push_home(T_world_tcp[:3, :3], q1)

    def roll_and_push(self, angle: float, R_world_tcp: np.ndarray, about: np.ndarray | None = None) -> Move:
        """Turn the TCP to ``angle`` [rad] about the world direction ``about`` (default the axis) from
        ``R_world_tcp``, about the TCP, then push home."""
        T = np.eye(4)
        T[:3, :3] = axis_angle_to_matrix(self.axis if about is None else about, angle) @ R_world_tcp
        T[:3, 3] = self.tcp()
        return self.turn_then_push(T)

    def pivot_and_push(self, angle: float, about: np.ndarray) -> Move:
        """From the planned orientation at the TCP's position now, turn A by ``angle`` [rad] about the world
        direction ``about`` through its leading point (``tip_in_tcp``), then push home."""
        if self.tip_in_tcp is None:
            raise ValueError("pivot_and_push: no leading point (tip_in_tcp) to pivot about")
        R0 = self.T_world_tcp_seat[:3, :3]
        lead = R0 @ np.asarray(self.tip_in_tcp, float)
        Rt = axis_angle_to_matrix(about, angle)
        T = np.eye(4)
        T[:3, :3] = Rt @ R0
        T[:3, 3] = self.tcp() + lead - Rt @ lead  # the leading point stays where it is
        return self.turn_then_push(T)

    def hold(self, q: np.ndarray, duration: float) -> str | None:
        """Command ``q`` [rad] for ``duration`` [s]; why physics blew up, or None."""
        for _ in range(int(round(duration / self.arm.control_dt))):
            bad = self.arm.step(q, self.gripper)
            if bad:
                return bad
        return None

    def release(self, release: Segment, swing: float) -> tuple[str | None, np.ndarray]:
        """Open the gripper while pressing A home by ``release_preload`` (compliant, so a bounded push), the TCP
        following the pads forward by ``swing`` [m]; then command where the arm is, so restoring the stiffness
        adds no force. Returns (unstable, the arm command [rad] it rests at)."""
        arm, ik, cfg = self.arm, self.ik, self.cfg
        T = arm.tcp_pose()
        T[:3, 3] += cfg.release_preload * self.axis
        q_press = ik.solve(T, arm.joint_positions())
        if q_press is None:
            q_press = arm.joint_positions()
        T[:3, 3] += swing * T[:3, 2]
        q_open = ik.solve(T, q_press)
        if q_open is None:
            q_open = q_press
        n_rel = max(1, int(math.ceil(release.duration / arm.control_dt)))
        for k in range(1, n_rel + 1):
            x = float(min_jerk(k / n_rel))
            bad = arm.step(q_press + x * (q_open - q_press), release.gripper_start + x * (release.gripper_end - release.gripper_start))
            if bad:
                return bad, q_press
        q = arm.joint_positions()
        for _ in range(cfg.release_settle_ticks):
            bad = arm.step(q, release.gripper_end)
            if bad:
                return bad, q
        return None, q
