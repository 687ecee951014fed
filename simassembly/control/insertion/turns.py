"""The jam recoveries: A is in part way and stuck, so the arm turns it by a list of steps, pushing home after
each, and ends at the turn that went deepest.

* :class:`Roll` (spiral): about the insertion axis, about the TCP: the estimate's turn about the axis jams
  the pins;
* :class:`Pivot` (spiral, with A's leading point known): about both normals of the axis, through A's leading
  point: A turned in the hand binds its tips;
* :class:`Tilt` (peck): about both normals of the axis, about the TCP: the lip in, jammed by a tilted
  estimate of B.

A turn counts as deeper when it goes ``rock_gain`` [m] past the best so far; Pivot and Tilt stop at the first
turn that reaches the entry's verified depth.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from .base import Contact, InsertionStrategy, StrategyOutcome, register_strategy
from .motion import InsertionMotion, Move
from .straight import push_end

Turn = tuple[np.ndarray, float]  # (world direction turned about, angle [deg])


class TurnRecovery(InsertionStrategy):
    """Try each of :meth:`turns` in order; end at the deepest (module docstring)."""

    #: a turn reaching the verified depth ends the search (Roll tries every turn)
    stops_when_deep: ClassVar[bool] = True
    #: the turn to end at when none went deeper (None: stay at the last one tried)
    returns_level: ClassVar[bool] = True
    #: what the arm was doing if physics blows up, in words
    doing: ClassVar[str] = "while turning"
    #: the end's turn is skipped when it is the last one tried (the arm is already there)
    skips_return_to_last: ClassVar[bool] = False

    @abc.abstractmethod
    def turns(self, motion: InsertionMotion) -> Sequence[Turn]:
        """The turns to try, in order."""

    def level(self, motion: InsertionMotion) -> Turn:
        """The no-turn the recovery starts from (used when ``returns_level``)."""
        return (motion.axis, 0.0)

    @abc.abstractmethod
    def turn(self, motion: InsertionMotion, about: np.ndarray, deg: float) -> Move:
        """Turn A by ``deg`` about the world direction ``about``, then push home."""

    def run(self, motion: InsertionMotion, contact: Contact | None) -> StrategyOutcome:
        if contact is None:
            raise ValueError(f"{self.name}: a jam recovery starts from a contact")
        turns = list(self.turns(motion))
        target = contact.depth_needed(motion) if self.stops_when_deep else math.inf
        deepest = contact.advance(motion)
        best: Turn | None = self.level(motion) if self.returns_level else None
        push, deep_enough, tries = None, False, 0
        for about, deg in turns:
            m = self.turn(motion, about, deg)
            tries += 1
            push = m.stopped
            if m.unstable:
                return StrategyOutcome(self.name, False, tries=tries, unstable=m.unstable, unstable_while=self.doing)
            advance = contact.advance(motion)
            if advance >= target:
                best, deep_enough = (about, deg), True
                break
            if advance > deepest + motion.cfg.rock_gain:
                deepest, best = advance, (about, deg)
        if not deep_enough and best is not None and not (self.skips_return_to_last and turns and _same(best, turns[-1])):
            m = self.turn(motion, *best)
            push = m.stopped
            if m.unstable:
                return StrategyOutcome(self.name, False, tries=tries, unstable=m.unstable, unstable_while=self.doing)
        advance = contact.advance(motion)
        turn_deg = None if best is None else best[1]
        return StrategyOutcome(self.name, advance >= contact.depth_needed(motion), tries=tries, advance=advance,
                               turn_deg=turn_deg, push=push_end(push) if tries else None,
                               gave_up=None if deep_enough or not self.stops_when_deep else "no_deeper")


def _same(a: Turn, b: Turn) -> bool:
    return a[0] is b[0] and a[1] == b[1]


def _both_normals(motion: InsertionMotion, steps_deg: Sequence[float]) -> list[Turn]:
    u, v = motion.normals()
    return [(w, d) for d in steps_deg for w in (u, v)]


@register_strategy
class Roll(TurnRecovery):
    name: ClassVar[str] = "roll"
    doing = "while rocking"
    stops_when_deep = False
    skips_return_to_last = True

    def turns(self, motion: InsertionMotion) -> Sequence[Turn]:
        return [(motion.axis, d) for d in motion.cfg.roll_steps_deg]

    def turn(self, motion: InsertionMotion, about: np.ndarray, deg: float) -> Move:
        return motion.roll_and_push(math.radians(deg), motion.T_world_tcp_seat[:3, :3])

    @classmethod
    def describe(cls, outcome: StrategyOutcome) -> str:
        return f"rocked (deepest at {outcome.turn_deg or 0.0:+.0f} deg about the axis)"


@register_strategy
class Pivot(TurnRecovery):
    name: ClassVar[str] = "pivot"
    doing = "while pivoting"
    returns_level = False

    def turns(self, motion: InsertionMotion) -> Sequence[Turn]:
        return _both_normals(motion, motion.cfg.pivot_steps_deg)

    def turn(self, motion: InsertionMotion, about: np.ndarray, deg: float) -> Move:
        return motion.pivot_and_push(math.radians(deg), about)

    @classmethod
    def describe(cls, outcome: StrategyOutcome) -> str:
        return "pivoted (" + (f"{outcome.turn_deg:+.0f} deg" if outcome.turn_deg is not None else "none went deeper") + ")"


@register_strategy
class Tilt(TurnRecovery):
    name: ClassVar[str] = "tilt"
    doing = "while tilting"

    def turns(self, motion: InsertionMotion) -> Sequence[Turn]:
        return _both_normals(motion, motion.cfg.tilt_steps_deg)

    def level(self, motion: InsertionMotion) -> Turn:
        return (motion.normals()[0], 0.0)

    def turn(self, motion: InsertionMotion, about: np.ndarray, deg: float) -> Move:
        return motion.roll_and_push(math.radians(deg), motion.T_world_tcp_seat[:3, :3], about)

    @classmethod
    def describe(cls, outcome: StrategyOutcome) -> str:
        return f"tilted {outcome.turn_deg:+.0f} deg" if outcome.turn_deg else "level (no tilt went deeper)"
