"""The straight line to the estimated seat: the first strategy of every insertion.

Guarded, it watches the TCP's lag behind its command (``contact_lag``): a contact within
``seat_tolerance`` of the estimated seat is seated; one short of it hands over to the task's search
(``gave_up="contact"``). With ``push_untouched`` a line that met nothing pushes home past the estimated
seat (the seat is short when A sits farther back in the hand than estimated). Unguarded, it is the stiff
place of a task without a search radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from ..trajectory import Segment
from .base import Contact, InsertionStrategy, StrategyOutcome, mm, register_strategy
from .motion import InsertionMotion

_PUSHED = {"stall": "stalled (home)", "ik": "no IK to push further", "target": "reached the push target"}


def push_prose(push: str | None) -> str:
    """How a push ended, in words."""
    return _PUSHED.get(push or "target", "reached the push target")


def push_end(stopped: str | None) -> str:
    """A push :class:`~.motion.Move`'s stop reason as one of PUSH_ENDS."""
    return stopped if stopped in ("stall", "ik") else "target"


@register_strategy
@dataclass(frozen=True)
class Straight(InsertionStrategy):
    """The planned line ``segment`` from the pre-insert pose at depth ``depth_from`` [m] along the axis."""

    name: ClassVar[str] = "straight"
    segment: Segment
    depth_from: float
    guarded: bool = True
    push_untouched: bool = False

    def run(self, motion: InsertionMotion, contact: Contact | None = None) -> StrategyOutcome:
        bad, point = motion.follow(self.segment, self.guarded, self.depth_from)
        if bad:
            return StrategyOutcome(self.name, False, tries=1, guarded=self.guarded, unstable=bad, unstable_while="on the way in")
        if point is None:
            if not self.push_untouched:
                return StrategyOutcome(self.name, True, tries=1, past_seat=motion.depth() - motion.seat_depth, guarded=self.guarded)
            m = motion.push_home(motion.T_world_tcp_seat[:3, :3], motion.arm.joint_positions())
            return StrategyOutcome(self.name, True, tries=1, past_seat=motion.depth() - motion.seat_depth,
                                   push=push_end(m.stopped), unstable=m.unstable,
                                   unstable_while="while pushing" if m.unstable else None)
        depth = float(motion.axis @ point)
        seated = motion.seat_depth - depth < motion.cfg.seat_tolerance
        return StrategyOutcome(self.name, seated, tries=1, advance=0.0, past_seat=depth - motion.seat_depth,
                               gave_up=None if seated else "contact")

    @staticmethod
    def contact_of(outcome: StrategyOutcome, motion: InsertionMotion) -> Contact | None:
        """The contact a touched line ended at (its TCP is still there), for the search that follows."""
        if outcome.gave_up != "contact":
            return None
        return Contact(motion.tcp(), motion.depth())  # nothing moved since the line stopped there

    @classmethod
    def describe(cls, outcome: StrategyOutcome) -> str:
        if not outcome.guarded:
            return "straight to the seat"
        if outcome.gave_up == "contact":
            return ""  # the search that took over tells the rest
        if not math.isnan(outcome.advance):  # touched within the seat tolerance
            return f"seated on the straight line ({mm(-outcome.past_seat):.1f} mm short of the estimate)"
        if outcome.push is not None:
            return (f"straight in, no contact before the seat; push {push_prose(outcome.push)}, "
                    f"{mm(outcome.past_seat):.1f} mm past the estimated seat")
        return "straight in, no contact before the seat"
