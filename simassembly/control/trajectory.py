"""The phases of a pick-and-insert, min-jerk timing and the joint-space :class:`Segment` step.

A plan is a list of steps (:class:`Step`). Running a step on an
:class:`~simassembly.control.arm.Arm` yields each :class:`Phase` as it completes, so the
executor can judge the phase (grasp held? part still in the hand?) and stop the step there;
a step raises :class:`Unstable` when physics blows up under it.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

import numpy as np

from .arm import Arm

# Peak over mean speed of a min-jerk move: max of d(min_jerk)/ds, at s = 1/2 (= min_jerk_rate(0.5)).
# A move of mean speed v peaks at this times v, so durations are sized with it against speed caps.
MIN_JERK_PEAK_TO_MEAN = 1.875


class Phase(StrEnum):
    """One phase of the pick-and-insert, in plan order."""

    TO_PRE_GRASP = "to_pre_grasp"  # joint move to above the grasp
    APPROACH = "approach"  # straight down the grasp's approach axis
    CLOSE = "close"  # the gripper closes on A
    LIFT = "lift"  # straight up to the carry height
    TRANSIT = "transit"  # carry A to above B
    DESCEND = "descend"  # down to the pre-insert pose
    INSERT = "insert"  # along B's insertion axis to the seat
    RELEASE = "release"  # the gripper opens
    RETREAT = "retreat"  # back out along the approach


class Unstable(Exception):
    """Physics blew up (NaN/Inf state, a MuJoCo warning) while ``phase`` was running."""

    def __init__(self, reason: str, phase: Phase) -> None:
        super().__init__(f"{reason} during {phase.value}")
        self.reason = reason
        self.phase = phase


class Step(Protocol):
    """One step of a plan: it runs a fixed sequence of phases on an arm."""

    @property
    def phases(self) -> tuple[Phase, ...]:
        """The phases :meth:`run` yields, in order."""
        ...

    @property
    def duration(self) -> float:
        """Planned duration [s] (a closed-loop step may take longer)."""
        ...

    def run(self, arm: Arm, notes: list[object]) -> Generator[Phase, None, None]:
        """Drive ``arm``, yielding each phase of :attr:`phases` as it completes; raises :class:`Unstable`.
        What the step found out on the way is appended to ``notes``: a string, or a typed record that renders
        as one (a guarded insertion's :class:`~simassembly.control.insertion.InsertionOutcome`)."""
        ...


def min_jerk(s: np.ndarray | float) -> np.ndarray | float:
    """Min-jerk time scaling 10s^3 - 15s^4 + 6s^5 on [0, 1]."""
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def min_jerk_rate(s: float) -> float:
    """d/ds of :func:`min_jerk`."""
    return 30.0 * s * s * (1.0 - s) ** 2


@dataclass
class Segment:
    """One phase in joint space: waypoints ``q`` (K,6) [rad] traversed in ``duration`` [s] with min-jerk
    timing (arc length in waypoint index), the gripper ctrl ramped from ``gripper_start`` to ``gripper_end``."""

    phase: Phase
    q: np.ndarray
    duration: float
    gripper_start: float
    gripper_end: float

    @property
    def phases(self) -> tuple[Phase, ...]:
        return (self.phase,)

    def run(self, arm: Arm, notes: list[object]) -> Generator[Phase, None, None]:
        """Track the segment tick by tick (position plus velocity feed-forward), then yield its phase."""
        dt = arm.control_dt
        for k in range(1, max(1, int(math.ceil(self.duration / dt))) + 1):
            q, qd, g = segment_setpoint(self, k * dt)
            bad = arm.step(q, g, qd)
            if bad:
                raise Unstable(bad, self.phase)
        yield self.phase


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
