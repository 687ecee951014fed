"""The spiral search: pressing ``preload`` beyond the contact depth (first in place for ``press_time``), the TCP
spirals out in the plane normal to the axis (Archimedean, ``pitch`` between turns, out to ``radius``) until it
advances ``entry_advance`` past the contact depth. Then it pushes home, stopping where the TCP stalls.

The entry counts only when the push went ``verify_fraction`` of the contact-to-seat distance deeper (A
tilting in the hand also lets the TCP advance). A stall with the tips in (``jam_advance``) short of where the
estimate puts the seat rocks A about the axis (:class:`~.turns.Roll`), then, still short, pivots it about its
leading point (:class:`~.turns.Pivot`). An entry that does not verify is false: the TCP backs off to the
spiral and searches on, up to ``max_false_entries``; the next entry counts only ``rearm_travel`` further along
the spiral (:class:`EntryGuard`), where the tips are no longer sunk where the last push stalled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .base import Contact, InsertionStrategy, StrategyOutcome, mm, register_strategy
from .motion import InsertionMotion, archimedean_step
from .straight import push_end, push_prose
from .turns import Pivot, Roll


@dataclass
class EntryGuard:
    """The spiral search's entry test: the TCP more than ``entry_advance`` [m] deeper along the axis than the
    first contact ``contact_depth`` [m] is an entry, except within ``rearm_travel`` [m] of spiral path after a
    false one, where the tips are still sunk where that push stalled."""

    contact_depth: float
    entry_advance: float
    rearm_travel: float
    since_false: float = math.inf  # [m] of spiral path since the last false entry

    def travelled(self, path: float) -> None:
        """The spiral moved on by ``path`` [m]."""
        self.since_false += path

    def entered(self, tcp_depth: float) -> bool:
        """Whether the TCP at ``tcp_depth`` [m] along the axis counts as an entry."""
        return self.since_false >= self.rearm_travel and tcp_depth > self.contact_depth + self.entry_advance

    def false_entry(self) -> None:
        """The last entry's push did not go deep enough: disarm until the spiral has moved ``rearm_travel`` on."""
        self.since_false = 0.0


@dataclass
class _SpiralPath:
    """Where the spiral is: angle [rad], radius [m] about ``centre`` in the plane ``u``, ``v``."""

    centre: np.ndarray
    u: np.ndarray
    v: np.ndarray
    R_world_tcp: np.ndarray
    pitch: float
    theta: float = 0.0
    r: float = 0.0

    def advance(self, step_len: float) -> None:
        self.theta, self.r = archimedean_step(self.theta, self.r, step_len, self.pitch)

    def pose(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R_world_tcp
        T[:3, 3] = self.centre + self.r * (math.cos(self.theta) * self.u + math.sin(self.theta) * self.v)
        return T


@register_strategy
@dataclass(frozen=True)
class Spiral(InsertionStrategy):
    name: ClassVar[str] = "spiral"
    search_pattern: ClassVar[bool] = True
    radius: float  # [m] of the search
    pitch: float  # [m] between the spiral's turns

    def run(self, motion: InsertionMotion, contact: Contact | None) -> StrategyOutcome:
        if contact is None:
            raise ValueError("spiral: the search starts from a contact")
        cfg, arm = motion.cfg, motion.arm
        u, v = motion.normals()
        path = _SpiralPath(contact.point + cfg.preload * motion.axis, u, v, motion.T_world_tcp_seat[:3, :3], self.pitch)
        guard = EntryGuard(contact.depth, cfg.entry_advance, cfg.rearm_travel)
        step_len = cfg.speed * arm.control_dt * cfg.ik_every
        press_ticks = int(round(cfg.press_time / (arm.control_dt * cfg.ik_every)))
        q_a, k, t_search, false_entries = arm.joint_positions(), 0, 0.0, 0

        def out(entries: int = 0, **kw) -> StrategyOutcome:
            return StrategyOutcome(self.name, tries=false_entries + entries, where=path.r, elapsed=t_search,
                                   false_entries=false_entries, **kw)

        while path.r <= self.radius:
            if k >= press_ticks:  # after the press, move along the spiral
                path.advance(step_len)
                guard.travelled(step_len)
            k += 1
            q_b = motion.ik.solve(path.pose(), q_a)
            if q_b is None:
                return out(went_in=False, gave_up="ik")
            entered = False
            for j in range(1, cfg.ik_every + 1):
                bad = arm.step(q_a + (j / cfg.ik_every) * (q_b - q_a), motion.gripper)
                t_search += arm.control_dt
                if bad:
                    return out(went_in=False, unstable=bad, unstable_while="during the search")
                if guard.entered(motion.depth()):
                    entered = True
                    break
            q_a = q_b
            if not entered:
                continue
            entry = self._push_in(motion, contact)
            if entry.unstable or entry.went_in:
                return out(entries=1, **_entry_fields(entry))
            false_entries += 1  # A tilted in the hand, a tip caught in a chamfer: back off, go on searching
            if false_entries > cfg.max_false_entries:
                return out(went_in=False, gave_up="false_entries", **_entry_fields(entry, "went_in"))
            guard.false_entry()
            q_back = motion.ik.solve(path.pose(), arm.joint_positions())
            if q_back is None:
                return out(went_in=False, gave_up="ik", **_entry_fields(entry, "went_in"))
            bad = motion.hold(q_back, cfg.back_off_time)
            if bad:
                return out(went_in=False, unstable=bad, unstable_while="backing off")
            q_a = q_back
        return out(went_in=False, gave_up="radius")

    @staticmethod
    def _push_in(motion: InsertionMotion, contact: Contact) -> StrategyOutcome:
        """After an entry: push home, then the jam recoveries; ``went_in`` when the advance verifies the entry."""
        cfg = motion.cfg
        m = motion.push_home(motion.T_world_tcp_seat[:3, :3], motion.arm.joint_positions())
        push = push_end(m.stopped)
        if m.unstable:
            return StrategyOutcome("spiral", False, push=push, unstable=m.unstable, unstable_while="while pushing")
        advance, needed, recoveries = contact.advance(motion), contact.depth_needed(motion), []
        if cfg.jam_advance <= advance < (motion.seat_depth - contact.depth) + cfg.home_margin:
            recoveries.append(Roll().run(motion, contact))  # in the holes, stalled short of the estimated seat
        if not any(r.unstable for r in recoveries) and motion.tip_in_tcp is not None:
            if cfg.jam_advance <= contact.advance(motion) < needed:
                recoveries.append(Pivot().run(motion, contact))  # jammed short: A turned in the hand binds its tips
        for r in recoveries:
            push = r.push or push  # the last push home's end
            if r.unstable:
                return StrategyOutcome("spiral", False, push=push, unstable=r.unstable, unstable_while=r.unstable_while,
                                       recoveries=tuple(recoveries))
        advance = contact.advance(motion)
        return StrategyOutcome("spiral", advance >= needed, advance=advance, push=push, recoveries=tuple(recoveries))

    @classmethod
    def describe(cls, outcome: StrategyOutcome) -> str:
        if outcome.went_in:
            turns = "".join(f", {r.describe()}" for r in outcome.recoveries)
            return (f"in after {outcome.elapsed:.1f} s of search at {mm(outcome.where):.1f} mm from the contact point "
                    f"({outcome.false_entries} false entries); push {push_prose(outcome.push)}{turns}, "
                    f"{mm(outcome.advance):.1f} mm past the contact")
        gave_up = ": gave up, A would slip in the hand" if outcome.gave_up == "false_entries" else ""
        return (f"search found no opening within {mm(outcome.where):.1f} mm ({outcome.elapsed:.1f} s, "
                f"{outcome.false_entries} false entries){gave_up}")


def _entry_fields(entry: StrategyOutcome, *drop: str) -> dict:
    """The fields of a push-in outcome that the spiral's outcome carries."""
    kw = {"went_in": entry.went_in, "advance": entry.advance, "push": entry.push, "unstable": entry.unstable,
          "unstable_while": entry.unstable_while, "recoveries": entry.recoveries}
    for key in drop:
        kw.pop(key)
    return kw
