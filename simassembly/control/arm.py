"""The arm interface that plan steps run on: one control tick at a time, with joint and TCP sensing.

A step (a joint-space :class:`~simassembly.control.trajectory.Segment` or a closed-loop
:class:`~simassembly.control.insertion.GuardedInsertion`) needs nothing but this: it never reads
simulator state about the objects, only what a real arm's encoders tell it. The
:class:`~simassembly.control.executor.Executor` implements it on a MuJoCo scene.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from typing import Protocol

import numpy as np


class Arm(Protocol):
    """A position-servoed 6-joint arm with a parallel gripper, ticked at ``control_dt``."""

    @property
    def control_dt(self) -> float:
        """Seconds [s] of one control tick (one :meth:`step`)."""
        ...

    def step(self, q_arm: np.ndarray, gripper: float, qd_arm: np.ndarray | None = None) -> str | None:
        """Command arm joints ``q_arm`` [rad] moving at ``qd_arm`` [rad/s] and gripper ctrl ``gripper``
        (0 open .. 255 closed) for one tick; returns why physics became unstable, or None."""
        ...

    def tcp_pose(self) -> np.ndarray:
        """``T_world_tcp``, 4x4 [m]: the TCP's measured pose (forward kinematics of the joint encoders)."""
        ...

    def joint_positions(self) -> np.ndarray:
        """The measured arm joint positions (6,) [rad] (a copy)."""
        ...

    def compliant(self, stiffness_scale: float) -> AbstractContextManager[None]:
        """Inside the block the arm servos are softened (stiffness times ``stiffness_scale``, damping times its
        square root), so a command beyond a contact becomes a bounded push; restored on exit."""
        ...
