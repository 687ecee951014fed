"""The peck search (lids, caps): a lid held by its knob turns in the hand when dragged over a rim, so instead
of sliding, the TCP lifts ``peck_lift`` off the contact, steps in the air to the next of :func:`search_points`
(the spiral's points ``pitch`` apart about the planned line, nearest first) and comes down again under the
guard (``contact_lag``), towards ``overshoot`` past the estimated seat.

A try where A stops within ``entry_advance`` of the first contact's depth is blocked, and the next one is
tried. One that goes deeper is in and ends the search; if it stopped short of ``verify_fraction`` of the
estimated contact-to-seat distance (the lip in, jammed by a tilted estimate of B; or the estimate's depth is
off), :class:`~.turns.Tilt` tilts and drops it. With no opening, A is released at the try that went deepest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .base import Contact, InsertionStrategy, StrategyOutcome, mm, register_strategy
from .motion import InsertionMotion, archimedean_step
from .turns import Tilt


def search_points(radius: float, pitch: float) -> np.ndarray:
    """Points (N, 2) [m] of an Archimedean spiral about the origin, ``pitch`` apart along it and between its
    turns, out to ``radius`` [m]: the tries of the peck pattern, nearest first; the first is the origin.
    Every point of the disc lies within about ``pitch / 2`` of one of them (plus the 2D packing excess)."""
    if not (radius >= 0.0 and pitch > 0.0):
        raise ValueError(f"search_points: radius {radius!r} m must be >= 0 and pitch {pitch!r} m > 0")
    pts, theta, r = [(0.0, 0.0)], 0.0, 0.0
    while True:
        theta, r = archimedean_step(theta, r, pitch, pitch)  # arc step ~ pitch
        if r > radius:
            return np.array(pts)
        x, y = r * math.cos(theta), r * math.sin(theta)
        if math.hypot(x - pts[-1][0], y - pts[-1][1]) >= 0.5 * pitch:  # the spiral's first step is short: skip it
            pts.append((x, y))


@register_strategy
@dataclass(frozen=True)
class Peck(InsertionStrategy):
    name: ClassVar[str] = "peck"
    search_pattern: ClassVar[bool] = True
    radius: float  # [m] of the search
    pitch: float  # [m] between the tries

    def run(self, motion: InsertionMotion, contact: Contact | None) -> StrategyOutcome:
        if contact is None:
            raise ValueError("peck: the search starts from a contact")
        u, v = motion.normals()
        points = search_points(self.radius, self.pitch)
        best_advance, best = 0.0, 0  # the try that went deepest: where A is released if none goes in
        for i in [*range(1, len(points)), None]:  # the origin is where A touched first
            if i is None:  # no opening: go back to the deepest try, unless the last one was it
                if best == len(points) - 1:
                    break
                i = best
            bad = self._peck_at(motion, contact, points[i], u, v)
            if bad:
                return StrategyOutcome(self.name, False, tries=i, unstable=bad, unstable_while="during the peck search")
            advance = contact.advance(motion)
            if advance < motion.cfg.entry_advance:  # blocked where it first touched: the lip is on the rim here
                if advance > best_advance + motion.cfg.rock_gain:  # the same margin as the rocking's "deeper"
                    best_advance, best = advance, i
                continue
            # down past the rim: in. Short of the estimated seat it may be in part way, jammed: tilt and drop.
            # A stop that no tilt deepens is home (the seat estimate is off too): stepping away would drag the lip.
            where = float(math.hypot(*points[i]))
            if advance >= contact.depth_needed(motion):
                return StrategyOutcome(self.name, True, tries=i, where=where, advance=advance)
            tilt = Tilt().run(motion, contact)
            return StrategyOutcome(self.name, tilt.unstable is None, tries=i, where=where, advance=tilt.advance,
                                   unstable=tilt.unstable, unstable_while=tilt.unstable_while, recoveries=(tilt,))
        return StrategyOutcome(self.name, False, tries=len(points) - 1, where=float(np.hypot(*points[best])),
                               advance=best_advance, gave_up="radius")

    @staticmethod
    def _peck_at(motion: InsertionMotion, contact: Contact, xy: np.ndarray, u: np.ndarray, v: np.ndarray) -> str | None:
        """Lift off the rim, step across in the air to ``xy`` [m] off the planned line, come down under the guard."""
        cfg, axis, T_seat = motion.cfg, motion.axis, motion.T_world_tcp_seat
        line = T_seat[:3, 3] - float(axis @ T_seat[:3, 3]) * axis  # the planned line, at depth 0
        above = line + (contact.depth - cfg.peck_lift) * axis + xy[0] * u + xy[1] * v
        for goal in (motion.tcp() - cfg.peck_lift * axis, above):  # off the rim, then across in the air
            T = T_seat.copy()
            T[:3, 3] = goal
            m = motion.drive(T, motion.arm.joint_positions(), cfg.speed, lambda _: None)
            if m.unstable:
                return m.unstable
        T = T_seat.copy()
        T[:3, 3] = above + (motion.seat_depth + cfg.overshoot - float(axis @ above)) * axis
        return motion.drive(T, motion.arm.joint_positions(), cfg.push_speed, motion.touched).unstable

    @classmethod
    def describe(cls, outcome: StrategyOutcome) -> str:
        if outcome.gave_up == "radius":
            return (f"peck search found no opening ({outcome.tries} pecks); released "
                    f"{mm(outcome.where):.1f} mm from the planned line, {mm(outcome.advance):.1f} mm past the first contact")
        tilted = "".join(f", {r.describe()}" for r in outcome.recoveries)
        return f"in at peck {outcome.tries}, {mm(outcome.where):.1f} mm from the planned line{tilted}; " \
               f"{mm(outcome.advance):.1f} mm past the first contact"
