"""The plan's last step for a guarded insertion: :class:`GuardedInsertion` strings the strategies together.

1. *Compliant*: the arm's joint servos are softened (kp times ``stiffness_scale``, kv times its square
   root), so a position command beyond a contact becomes a bounded push (impedance control through position
   servos) and A can slide into a chamfer.
2. :class:`~.straight.Straight`: the guarded line to the estimated seat. A contact within ``seat_tolerance``
   of the seat is seated. A line that met nothing goes on: the spiral pattern pushes home (the seat is short
   when A sits farther back in the hand than estimated), the others seek (:class:`~.seek.Seek`).
3. A contact short of the seat hands over to the task's search pattern (``[insertion] search_pattern``):
   :class:`~.spiral.Spiral` or :class:`~.peck.Peck`, each with its jam recoveries (:mod:`.turns`).
4. The gripper opens while the arm still presses A home by ``release_preload``; then the command is set to
   where the arm is (no force jump) and the stiffness restored.
5. *Retreat*: back out along the TCP's approach axis by the planner's retreat distance, from where the search
   left the arm (it no longer is where the plan's later waypoints assumed).

A task without a search radius places A on the stiff planned line, then seeks if it has a seek depth.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from ...errors import UnknownNameError
from ..arm import Arm
from ..ik import IKSolver
from ..trajectory import Phase, Segment, Unstable
from .base import InsertionOutcome, InsertionStrategy, StrategyOutcome, get_strategy, strategy_names
from .config import SearchConfig
from .motion import InsertionMotion
from .peck import Peck  # noqa: F401 - registers the pattern
from .seek import Seek
from .spiral import Spiral  # noqa: F401 - registers the pattern
from .straight import Straight


@dataclass
class GuardedInsertion:
    """The plan's last step for a search insertion: phases INSERT, RELEASE, RETREAT.

    ``insert``, ``release`` and ``retreat`` are the planned straight segments: the guarded move follows
    ``insert``'s joint waypoints and timing, the release takes ``release``'s duration and gripper commands,
    the retreat ``retreat``'s duration and gripper commands along a line re-solved from wherever the search
    ended (a hold there when that line has no IK solution).

    The gripper opens while the arm still presses A home (the 2F-85's pads swing back as they open and would
    otherwise tilt a seated part out), so INSERT completes with A released and RELEASE completes at the same
    instant. :attr:`outcome` holds what the insertion did once :meth:`run` has passed INSERT.
    """

    insert: Segment
    release: Segment
    retreat: Segment
    T_world_tcp_start: np.ndarray  # TCP at the pre-insert pose, 4x4 [m]
    T_world_tcp_seat: np.ndarray  # TCP at the estimated seat, 4x4 [m]
    axis: np.ndarray  # unit insertion direction (world)
    radius: float  # [m] of the search (0: no search, the stiff line)
    pitch: float  # [m] between the search's turns or tries
    ik: IKSolver
    retreat_distance: float  # [m] back along the TCP's approach axis after the release
    release_swing: float = 0.0  # [m] the TCP follows the pads forward by this while they open
    config: SearchConfig = SearchConfig()
    pattern: str = "spiral"  # the search strategy's registered name (a task's search_pattern)
    seek_depth: float = 0.0  # [m] past the estimated seat, A goes on under the guard until it touches (0: stop at the seat)
    tip_in_tcp: np.ndarray | None = None  # [m] A's leading point in the TCP frame (planner.leading_point_in_tcp); None: no pivot

    phases: ClassVar[tuple[Phase, ...]] = (Phase.INSERT, Phase.RELEASE, Phase.RETREAT)

    def __post_init__(self) -> None:
        patterns = strategy_names(search_patterns_only=True)
        if self.pattern not in patterns:
            raise UnknownNameError("search pattern", str(self.pattern), patterns)

    @property
    def duration(self) -> float:
        """Planned duration [s] of the three segments; the search takes what it needs on top."""
        return self.insert.duration + self.release.duration + self.retreat.duration

    def search(self) -> InsertionStrategy:
        """The task's search pattern, sized by the step's radius and pitch."""
        return get_strategy(self.pattern)(radius=self.radius, pitch=self.pitch)

    def run(self, arm: Arm, notes: list[object]) -> Generator[Phase, None, None]:
        motion = InsertionMotion(arm, self.ik, self.config, np.asarray(self.axis, float), self.T_world_tcp_seat,
                                 self.insert.gripper_end, self.tip_in_tcp)
        out, q_end = self._insert_and_release(motion)
        notes.append(out)
        if out.unstable:
            raise Unstable(out.unstable, Phase.INSERT)
        yield Phase.INSERT
        yield Phase.RELEASE  # done while pressing, above
        yield from self._retreat_from(arm, q_end).run(arm, notes)

    def _insert_and_release(self, motion: InsertionMotion) -> tuple[InsertionOutcome, np.ndarray]:
        """Steps 1-4 of the module docstring, in closed loop; the outcome and the arm command the release rests at."""
        soft = lambda: motion.arm.compliant(self.config.stiffness_scale)  # noqa: E731
        depth_from = float(motion.axis @ self.T_world_tcp_start[:3, 3])
        if self.radius <= 0:  # no search: the stiff line to the estimated seat, as an unguarded place, then the seek
            line = Straight(self.insert, depth_from, guarded=False).run(motion)
            if line.unstable:
                return self._finish(motion, [line])
            with soft():
                return self._finish(motion, [line] + ([Seek(self.seek_depth).run(motion)] if self.seek_depth > 0 else []))
        with soft():
            return self._finish(motion, self._search(motion, depth_from))

    def _search(self, motion: InsertionMotion, depth_from: float) -> list[StrategyOutcome]:
        """Steps 2-3: the guarded line, then the seek or the task's search pattern."""
        push_untouched = self.pattern == "spiral" and self.seek_depth <= 0
        line = Straight(self.insert, depth_from, guarded=True, push_untouched=push_untouched).run(motion)
        if line.unstable:
            return [line]
        if line.gave_up == "contact":
            return [line, self.search().run(motion, Straight.contact_of(line, motion))]
        untouched = math.isnan(line.advance)
        if untouched and not push_untouched and self.seek_depth > 0:
            return [line, Seek(self.seek_depth).run(motion)]
        return [line]

    def _finish(self, motion: InsertionMotion, steps: list[StrategyOutcome]) -> tuple[InsertionOutcome, np.ndarray]:
        """The outcome of ``steps``; unless one was unstable, step 4 (the release) first."""
        first, final = steps[0], steps[-1]
        out = InsertionOutcome(tuple(steps), contact_to_seat=float("nan") if math.isnan(first.advance) else -first.past_seat)
        if final.unstable:
            return replace(out, unstable=final.unstable, unstable_while=final.unstable_while), motion.arm.joint_positions()
        bad, q_end = motion.release(self.release, self.release_swing)
        return replace(out, unstable=bad), q_end

    def _retreat_from(self, arm: Arm, q_rest: np.ndarray) -> Segment:
        """The planned retreat, re-solved from the TCP's measured pose with the arm commanded at ``q_rest`` [rad]."""
        T_now = arm.tcp_pose()
        T_back = T_now.copy()
        T_back[:3, 3] -= self.retreat_distance * T_now[:3, 2]  # back out along the approach, as the planned retreat does
        line = self.ik.solve_line(T_now, T_back, q_rest)
        q = line if line is not None else np.array([q_rest, q_rest])
        return Segment(Phase.RETREAT, q, self.retreat.duration, self.retreat.gripper_start, self.retreat.gripper_end)

