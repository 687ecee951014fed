"""The seek past the estimated seat: A goes on under the guard, up to ``seek_depth`` [m] further, and is
released where it touches (a task's ``[insertion] seek_depth_mm``: the seat is as deep as A goes)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .base import Contact, InsertionStrategy, StrategyOutcome, mm, register_strategy
from .motion import InsertionMotion


@register_strategy
@dataclass(frozen=True)
class Seek(InsertionStrategy):
    name: ClassVar[str] = "seek"
    seek_depth: float  # [m] past the estimated seat

    def run(self, motion: InsertionMotion, contact: Contact | None = None) -> StrategyOutcome:
        a_from = motion.depth()
        T = motion.T_world_tcp_seat.copy()
        T[:3, 3] = T[:3, 3] + self.seek_depth * motion.axis
        m = motion.drive(T, motion.arm.joint_positions(), motion.cfg.speed, motion.touched)
        if m.unstable:
            return StrategyOutcome(self.name, False, tries=1, unstable=m.unstable, unstable_while="seeking past the seat")
        touched = m.stopped == "contact"
        return StrategyOutcome(self.name, touched, tries=1, travel=motion.depth() - a_from, where=self.seek_depth,
                               gave_up=None if touched else "no_contact")

    @classmethod
    def describe(cls, outcome: StrategyOutcome) -> str:
        if outcome.went_in:
            return f"touched {mm(outcome.travel):.1f} mm past the seat"
        return f"no contact within {mm(outcome.where):.0f} mm past the seat"
