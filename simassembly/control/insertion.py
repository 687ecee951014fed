"""Compliant, guarded insertion with a spiral search: the peg-in-hole routine a real arm runs.

Used for tasks whose ``[insertion] search_radius_mm`` is > 0 (the plug: 0.3-0.6 mm hole clearance,
far tighter than any pose estimate from depth cameras). The planner then ends its plan with one
:class:`GuardedInsertion` step, which owns the insert, release and retreat phases. Sensing is the
robot's own (:class:`~simassembly.control.arm.Arm`): joint encoders and forward kinematics, no
simulator state about A or B.

1. *Compliant*: the arm's joint servos are softened (kp times ``stiffness_scale``, kv times its
   square root), so a position command beyond a contact becomes a bounded push (impedance control
   through position servos) and A can slide into a chamfer.
2. *Guarded straight move* along the planned line. If the TCP falls behind its command along the
   insertion axis by ``contact_lag``, A has met something. Contact within ``seat_tolerance`` of the
   estimated seat means seated; done. No contact before the estimated seat means the tips went in
   untouched: the spiral pattern then pushes home as in step 4 (the seat is short when A sits farther
   back in the hand than estimated); otherwise the seek below, if any.
3. *Spiral search* otherwise: pressing ``preload`` beyond the contact depth (first in place for
   ``press_time``), the TCP spirals out in the plane normal to the axis (Archimedean, pitch and
   radius from the task) until the TCP advances ``entry_advance`` past the contact depth.
4. *Push*: straight along the axis to ``overshoot`` beyond the estimated seat, stopping early
   when the TCP stalls (``stall_lag`` behind). The entry counts only if the TCP went
   ``verify_fraction`` of the contact-to-seat distance deeper (A tilting in the hand also lets the
   TCP advance). A stall with the tips well inside (``jam_advance``) is a jam from the estimate's turn
   about the axis: the TCP rocks about the axis by ``roll_steps_deg`` in turn, pushing after each.
   Otherwise it backs off to the spiral and searches on, up to ``max_false_entries``. The compliant
   press keeps the tips sunk where such a push stalled (a tip in a hole's lead-in, A tilted), so the
   next entry counts only ``rearm_travel`` further along the spiral (:class:`EntryGuard`): re-detected
   on the next tick, it was the same false entry again, and each push shoves A back in the hand.
5. The gripper opens while the arm still presses A home by ``release_preload``; then the command is
   set to where the arm is (no force jump) and the stiffness restored.
6. *Retreat*: back out along the TCP's approach axis by the planner's retreat distance, from where
   the search left the arm (it no longer is where the plan's later waypoints assumed).

The ``peck`` pattern (a task's ``[insertion] search_pattern``; lids, caps) replaces steps 3-4: a lid
held by its knob turns in the hand when dragged over a rim, so instead of sliding, the TCP lifts
``peck_lift`` off the contact, steps in the air to the next of :func:`search_points` (the spiral's
points ``pitch`` apart, about the planned line, nearest first) and comes down again under the guard
(``contact_lag``), towards ``overshoot`` past the estimated seat. A try where A stops within
``entry_advance`` of the first contact's depth is blocked, and the next one is tried. One that goes
deeper is in and ends the search; if it stopped short of ``verify_fraction`` of the estimated
contact-to-seat distance (the lip in, jammed by a tilted estimate of B; or the estimate's depth is
off), it first *tilts and drops*: the TCP tilts by ``tilt_steps_deg`` about the two directions
normal to the axis, pushing after each, and ends at the tilt that went deepest. With no opening, A
is released at the try that went deepest.

Distances [m], speeds [m/s], times [s].
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import ConfigError, UnknownNameError
from ..geometry import axis_angle_to_matrix, perpendicular_basis
from ..tasks.spec import SEARCH_PATTERNS
from .arm import Arm
from .ik import IKSolver
from .trajectory import Phase, Segment, Unstable, min_jerk, segment_setpoint


@dataclass(frozen=True)
class SearchConfig:
    stiffness_scale: float = 0.2
    contact_lag: float = 0.0015
    seat_tolerance: float = 0.0015
    preload: float = 0.002
    entry_advance: float = 0.0015
    speed: float = 0.01
    ik_every: int = 4  # control ticks per IK solve; joints interpolated in between
    push_speed: float = 0.01
    overshoot: float = 0.010  # [m] the push goes up to this beyond the estimated seat (a stall stops it first)
    stall_lag: float = 0.003
    press_time: float = 0.3
    release_preload: float = 0.0
    release_settle_ticks: int = 10  # control ticks commanding the measured joints before the stiffness returns
    verify_fraction: float = 0.75  # an entry counts when the push then goes this fraction of contact-to-seat deeper
    jam_advance: float = 0.004  # [m] past the contact: the tips are in the holes; a stall beyond is a jam
    home_margin: float = 0.002  # [m] a stall this far beyond the estimated seat is home: no rocking
    rock_gain: float = 0.0005  # [m] a turn that goes this much deeper is kept as the best
    roll_steps_deg: tuple[float, ...] = (2.0, -2.0, 4.0, -4.0, 6.0, -6.0)
    back_off_time: float = 0.2  # [s] held at the spiral after a false entry before searching on
    rearm_travel: float = 0.0015  # [m] of spiral path after a false entry before an entry counts again
    max_false_entries: int = 10  # each failed push shoves A back in the hand a little: give up before it slips away
    peck_lift: float = 0.003  # [m] the peck pattern lifts A this far back off the contact between tries
    tilt_steps_deg: tuple[float, ...] = (3.0, -3.0, 6.0, -6.0)  # peck: tilts normal to the axis when A sticks part way in
    # spiral: a jam short of the seat turns A about its leading point by these about each normal of the axis
    pivot_steps_deg: tuple[float, ...] = (3.0, -3.0, 6.0, -6.0)

    def __post_init__(self) -> None:
        for name in ("stiffness_scale", "contact_lag", "entry_advance", "speed", "push_speed", "stall_lag", "press_time"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"SearchConfig.{name}={getattr(self, name)!r}: must be > 0")
        if not self.rearm_travel >= 0:
            raise ConfigError(f"SearchConfig.rearm_travel={self.rearm_travel!r} m: must be >= 0")
        for name in ("ik_every", "max_false_entries"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "ik_every" else 0):
                raise ConfigError(f"SearchConfig.{name}={v!r}: must be an integer >= {1 if name == 'ik_every' else 0}")


@dataclass
class EntryGuard:
    """The spiral search's entry test (module docstring, steps 3-4): the TCP more than ``entry_advance`` [m]
    deeper along the axis than the first contact ``contact_depth`` [m] is an entry, except within
    ``rearm_travel`` [m] of spiral path after a false one, where the tips are still sunk where that push stalled."""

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


def search_points(radius: float, pitch: float) -> np.ndarray:
    """Points (N, 2) [m] of an Archimedean spiral about the origin, ``pitch`` apart along it and between its
    turns, out to ``radius`` [m]: the tries of the peck pattern, nearest first; the first is the origin.
    Every point of the disc lies within about ``pitch / 2`` of one of them (plus the 2D packing excess)."""
    if not (radius >= 0.0 and pitch > 0.0):
        raise ValueError(f"search_points: radius {radius!r} m must be >= 0 and pitch {pitch!r} m > 0")
    pts, theta, r = [(0.0, 0.0)], 0.0, 0.0
    while True:
        theta += pitch / max(r, 0.5 * pitch)  # arc step ~ pitch
        r = pitch * theta / (2.0 * math.pi)
        if r > radius:
            return np.array(pts)
        x, y = r * math.cos(theta), r * math.sin(theta)
        if math.hypot(x - pts[-1][0], y - pts[-1][1]) >= 0.5 * pitch:  # the spiral's first step is short: skip it
            pts.append((x, y))


@dataclass
class _Outcome:
    unstable: str | None  # a reason when physics blew up, else None
    note: str  # what the routine did, for the trial's detail
    q_end: np.ndarray  # arm joints [rad] the command rests at


@dataclass
class GuardedInsertion:
    """The plan's last step for a search insertion: phases INSERT, RELEASE, RETREAT.

    ``insert``, ``release`` and ``retreat`` are the planned straight segments: the guarded move
    follows ``insert``'s joint waypoints and timing, the release takes ``release``'s duration and
    gripper commands, the retreat ``retreat``'s duration and gripper commands along a line re-solved
    from wherever the search ended (a hold there when that line has no IK solution).

    The gripper opens while the arm still presses A home (the 2F-85's pads swing back as they open
    and would otherwise tilt a seated part out), so INSERT completes with A released and RELEASE
    completes at the same instant.
    """

    insert: Segment
    release: Segment
    retreat: Segment
    T_world_tcp_start: np.ndarray  # TCP at the pre-insert pose, 4x4 [m]
    T_world_tcp_seat: np.ndarray  # TCP at the estimated seat, 4x4 [m]
    axis: np.ndarray  # unit insertion direction (world)
    radius: float  # [m] of the spiral search
    pitch: float  # [m] between the spiral's turns
    ik: IKSolver
    retreat_distance: float  # [m] back along the TCP's approach axis after the release
    release_swing: float = 0.0  # [m] the TCP follows the pads forward by this while they open
    config: SearchConfig = SearchConfig()
    pattern: str = "spiral"  # one of SEARCH_PATTERNS: "spiral" slides over B's face; "peck" lifts, steps, lowers
    seek_depth: float = 0.0  # [m] past the estimated seat, A goes on under the guard until it touches (0: stop at the seat)
    tip_in_tcp: np.ndarray | None = None  # [m] A's leading point in the TCP frame (planner.leading_point_in_tcp); None: no pivot

    phases: ClassVar[tuple[Phase, ...]] = (Phase.INSERT, Phase.RELEASE, Phase.RETREAT)

    def __post_init__(self) -> None:
        if self.pattern not in SEARCH_PATTERNS:
            raise UnknownNameError("search pattern", str(self.pattern), SEARCH_PATTERNS)

    @property
    def duration(self) -> float:
        """Planned duration [s] of the three segments; the search takes what it needs on top."""
        return self.insert.duration + self.release.duration + self.retreat.duration

    def run(self, arm: Arm, notes: list[str]) -> Generator[Phase, None, None]:
        out = self._insert_and_release(arm)
        notes.append(f"insertion: {out.note}")
        if out.unstable:
            raise Unstable(out.unstable, Phase.INSERT)
        yield Phase.INSERT
        yield Phase.RELEASE  # done while pressing, above
        yield from self._retreat_from(arm, out.q_end).run(arm, notes)

    def _retreat_from(self, arm: Arm, q_rest: np.ndarray) -> Segment:
        """The planned retreat, re-solved from the TCP's measured pose with the arm commanded at ``q_rest`` [rad]."""
        T_now = arm.tcp_pose()
        T_back = T_now.copy()
        T_back[:3, 3] -= self.retreat_distance * T_now[:3, 2]  # back out along the approach, as the planned retreat does
        line = self.ik.solve_line(T_now, T_back, q_rest)
        q = line if line is not None else np.array([q_rest, q_rest])
        return Segment(Phase.RETREAT, q, self.retreat.duration, self.retreat.gripper_start, self.retreat.gripper_end)

    def _insert_and_release(self, arm: Arm) -> _Outcome:
        """Steps 1-5 of the module docstring, in closed loop."""
        cfg, axis, dt = self.config, np.asarray(self.axis, float), arm.control_dt
        seg, release, ik = self.insert, self.release, self.ik
        g = seg.gripper_end
        tcp = lambda: arm.tcp_pose()[:3, 3]  # noqa: E731 - measured (forward kinematics of the encoders)
        a0, a_seat = float(axis @ self.T_world_tcp_start[:3, 3]), float(axis @ self.T_world_tcp_seat[:3, 3])

        def settle_here(note: str) -> _Outcome:
            # open the gripper while pressing A home by ``release_preload`` (compliant, so a bounded push)
            T = arm.tcp_pose()
            T[:3, 3] += cfg.release_preload * axis
            q_press = ik.solve(T, arm.joint_positions())
            if q_press is None:
                q_press = arm.joint_positions()
            T[:3, 3] += self.release_swing * T[:3, 2]
            q_open = ik.solve(T, q_press)
            if q_open is None:
                q_open = q_press
            n_rel = max(1, int(math.ceil(release.duration / dt)))
            for k in range(1, n_rel + 1):
                x = float(min_jerk(k / n_rel))
                bad = arm.step(q_press + x * (q_open - q_press), release.gripper_start + x * (release.gripper_end - release.gripper_start))
                if bad:
                    return _Outcome(bad, note, q_press)
            # then command where the arm is, so restoring the stiffness adds no force
            q = arm.joint_positions()
            for _ in range(cfg.release_settle_ticks):
                bad = arm.step(q, release.gripper_end)
                if bad:
                    return _Outcome(bad, note, q)
            return _Outcome(None, note, q)

        def drive(T_goal: np.ndarray, q_from: np.ndarray, speed: float, stop) -> tuple[str | None, str | None, np.ndarray]:
            """Move the TCP on a straight line to ``T_goal`` at ``speed``, IK every ``ik_every`` ticks;
            ``stop(tick)`` returns a reason to end early. Returns (unstable, stop reason, last command)."""
            p0 = tcp()
            dist = float(np.linalg.norm(T_goal[:3, 3] - p0))
            n = max(1, int(math.ceil(dist / (speed * dt * cfg.ik_every))))
            q_a = q_from
            for i in range(1, n + 1):
                T = T_goal.copy()
                T[:3, 3] = p0 + (i / n) * (T_goal[:3, 3] - p0)
                q_b = ik.solve(T, q_a)
                if q_b is None:
                    return None, "ik", q_a
                for j in range(1, cfg.ik_every + 1):
                    q = q_a + (j / cfg.ik_every) * (q_b - q_a)
                    bad = arm.step(q, g)
                    if bad:
                        return bad, None, q
                    why = stop(float(axis @ (p0 + (i - 1 + j / cfg.ik_every) / n * (T_goal[:3, 3] - p0))))
                    if why:
                        return None, why, q
                q_a = q_b
            return None, None, q_a

        stall = lambda cmd_axial: "stall" if cmd_axial - float(axis @ tcp()) > cfg.stall_lag else None  # noqa: E731

        def push_home(R_tcp: np.ndarray, q_from: np.ndarray) -> tuple[str | None, str | None]:
            """With the TCP's orientation ``R_tcp``, push along the axis to ``overshoot`` past the estimated seat,
            stopping when the TCP stalls (step 4). Returns (unstable, stop reason)."""
            T = np.eye(4)
            T[:3, :3] = R_tcp
            T[:3, 3] = tcp() + (a_seat + cfg.overshoot - float(axis @ tcp())) * axis
            bad, why, _ = drive(T, q_from, cfg.push_speed, stall)
            return bad, why

        def pushed(why: str | None) -> str:
            """How a push ended, for the trial's detail."""
            return "stalled (home)" if why == "stall" else "no IK to push further" if why == "ik" else "reached the push target"

        def turn_then_push(T: np.ndarray) -> tuple[str | None, str | None]:
            """Go to the TCP pose ``T`` (4x4, a turn) over ``press_time``, then push home along the axis."""
            q0 = arm.joint_positions()
            q1 = ik.solve(T, q0)
            if q1 is None:
                return None, "ik"
            n = max(1, int(round(cfg.press_time / dt)))
            for k in range(1, n + 1):
                bad = arm.step(q0 + (k / n) * (q1 - q0), g)
                if bad:
                    return bad, None
            return push_home(T[:3, :3], q1)

        def roll_and_push(angle: float, R0: np.ndarray, about: np.ndarray = axis) -> tuple[str | None, str | None]:
            """Turn the TCP to ``angle`` [rad] about the world direction ``about`` (default the insertion axis)
            from ``R0``, over ``press_time`` and about the TCP, then push home."""
            T = np.eye(4)
            T[:3, :3] = axis_angle_to_matrix(about, angle) @ R0
            T[:3, 3] = tcp()
            return turn_then_push(T)

        def pivot_and_push(angle: float, about: np.ndarray) -> tuple[str | None, str | None]:
            """From the planned orientation at the TCP's position now, turn A by ``angle`` [rad] about the world
            direction ``about`` through its leading point (``tip_in_tcp``), over ``press_time``, then push home."""
            R0 = self.T_world_tcp_seat[:3, :3]
            lead = R0 @ np.asarray(self.tip_in_tcp, float)
            Rt = axis_angle_to_matrix(about, angle)
            T = np.eye(4)
            T[:3, :3] = Rt @ R0
            T[:3, 3] = tcp() + lead - Rt @ lead  # the leading point stays where it is
            return turn_then_push(T)

        def peck(d_c: float) -> _Outcome:
            """The peck pattern (module docstring): A touched at depth ``d_c`` [m] along the axis, short of the seat."""
            u, v = perpendicular_basis(axis, helper=np.array([0.0, 0.0, 1.0]), fallback=np.array([1.0, 0.0, 0.0]))
            depth_needed = cfg.verify_fraction * (a_seat - d_c)
            line = self.T_world_tcp_seat[:3, 3] - float(axis @ self.T_world_tcp_seat[:3, 3]) * axis  # the planned line, at depth 0
            points = search_points(self.radius, self.pitch)
            best_advance, best = 0.0, 0  # the try that went deepest: where A is released if none goes in
            tries = [*range(1, len(points)), None]  # the origin is where A touched first
            for i in tries:
                if i is None:  # no opening: go back to the deepest try, unless the last one was it
                    if best == len(points) - 1:
                        break
                    i = best
                x, y = points[i]
                above = line + (d_c - cfg.peck_lift) * axis + x * u + y * v
                for goal in (tcp() - cfg.peck_lift * axis, above):  # off the rim, then across in the air
                    T = self.T_world_tcp_seat.copy()
                    T[:3, 3] = goal
                    bad, _, _ = drive(T, arm.joint_positions(), cfg.speed, lambda _: None)
                    if bad:
                        return _Outcome(bad, "unstable during the peck search", arm.joint_positions())
                T = self.T_world_tcp_seat.copy()
                T[:3, 3] = above + (a_seat + cfg.overshoot - float(axis @ above)) * axis
                bad, why, _ = drive(T, arm.joint_positions(), cfg.push_speed, touched)
                if bad:
                    return _Outcome(bad, "unstable during the peck search", arm.joint_positions())
                advance = float(axis @ tcp()) - d_c
                if advance < cfg.entry_advance:  # blocked where it first touched: the lip is on the rim here
                    if advance > best_advance + cfg.rock_gain:  # the same margin as the rocking's "deeper"
                        best_advance, best = advance, i
                    continue
                # down past the rim: in. Short of the estimated seat it may be in part way and jammed, A tilted
                # against B (a turned estimate): tilt-and-drop, pushing after each tilt about the two directions
                # normal to the axis, ending at the tilt that went deepest. Seat estimates are off too (B's depth
                # error), so a stop that no tilt deepens is home: stepping away would drag the lip over the rim.
                tilted = ""
                if advance < depth_needed:
                    R0, deepest, best_tilt = self.T_world_tcp_seat[:3, :3], advance, (u, 0.0)
                    for about, deg in ((w, d) for d in cfg.tilt_steps_deg for w in (u, v)):
                        bad, _ = roll_and_push(math.radians(deg), R0, about)
                        if bad:
                            return _Outcome(bad, "unstable while tilting", arm.joint_positions())
                        advance = float(axis @ tcp()) - d_c
                        if advance >= depth_needed:
                            best_tilt = (about, deg)
                            break
                        if advance > deepest + cfg.rock_gain:
                            deepest, best_tilt = advance, (about, deg)
                    else:
                        bad, _ = roll_and_push(math.radians(best_tilt[1]), R0, best_tilt[0])
                        if bad:
                            return _Outcome(bad, "unstable while tilting", arm.joint_positions())
                        advance = float(axis @ tcp()) - d_c
                    tilted = f", tilted {best_tilt[1]:+.0f} deg" if best_tilt[1] else ", level (no tilt went deeper)"
                return settle_here(f"in at peck {i} of {len(points) - 1}, {1000 * math.hypot(x, y):.1f} mm from the planned line{tilted}; "
                                   f"{1000 * advance:.1f} mm past the first contact (estimated seat {1000 * (a_seat - d_c):.1f} mm)")
            return settle_here(f"peck search found no opening within {1000 * self.radius:.1f} mm ({len(points) - 1} pecks); released "
                               f"{1000 * float(np.hypot(*points[best])):.1f} mm from the planned line, "
                               f"{1000 * best_advance:.1f} mm past the first contact")

        touched = lambda cmd_axial: "contact" if cmd_axial - float(axis @ tcp()) > cfg.contact_lag else None  # noqa: E731

        def seek_beyond(note: str) -> _Outcome:
            """At the estimated seat untouched: on under the guard up to ``seek_depth`` further, released where A touches."""
            if self.seek_depth <= 0:
                return settle_here(note)
            a_from = float(axis @ tcp())
            T = self.T_world_tcp_seat.copy()
            T[:3, 3] = T[:3, 3] + self.seek_depth * axis
            bad, why, q = drive(T, arm.joint_positions(), cfg.speed, touched)
            if bad:
                return _Outcome(bad, "unstable seeking past the seat", q)
            went = 1000 * (float(axis @ tcp()) - a_from)
            found = (f"touched {went:.1f} mm past the seat" if why == "contact"
                     else f"no contact within {1000 * self.seek_depth:.0f} mm past the seat")
            return settle_here(f"{note}; {found}")

        if self.radius <= 0:
            # --- no search: the stiff straight line to the estimated seat, as an unguarded place, then the seek
            n = max(1, int(math.ceil(seg.duration / dt)))
            for k in range(1, n + 1):
                q, qd, _ = segment_setpoint(seg, k * dt)
                bad = arm.step(q, g, qd)
                if bad:
                    return _Outcome(bad, "unstable on the way in", q)
            with arm.compliant(cfg.stiffness_scale):
                return seek_beyond("straight to the seat")

        with arm.compliant(cfg.stiffness_scale):
            # --- 2. guarded straight move along the planned line
            n = max(1, int(math.ceil(seg.duration / dt)))
            contact = None
            for k in range(1, n + 1):
                q, qd, _ = segment_setpoint(seg, k * dt)
                bad = arm.step(q, g, qd)
                if bad:
                    return _Outcome(bad, "unstable on the way in", q)
                cmd_axial = a0 + float(min_jerk(min(k * dt / seg.duration, 1.0))) * (a_seat - a0)
                if cmd_axial - float(axis @ tcp()) > cfg.contact_lag:
                    contact = tcp()
                    break
            if contact is None:
                if self.pattern == "spiral" and self.seek_depth <= 0:
                    # the tips went in untouched and A is at the estimated seat, which is short when A sits farther
                    # back in the hand than estimated: push home as after a search's entry (step 4)
                    bad, why = push_home(self.T_world_tcp_seat[:3, :3], arm.joint_positions())
                    if bad:
                        return _Outcome(bad, "unstable while pushing", arm.joint_positions())
                    return settle_here(f"straight in, no contact before the seat; push {pushed(why)}, "
                                       f"{1000 * (float(axis @ tcp()) - a_seat):.1f} mm past the estimated seat")
                return seek_beyond("straight in, no contact before the seat")
            d_c = float(axis @ contact)
            if a_seat - d_c < cfg.seat_tolerance:
                return settle_here(f"seated on the straight line ({1000 * (a_seat - d_c):.1f} mm short of the estimate)")

            if self.pattern == "peck":
                return peck(d_c)

            # --- 3. press where it touched (the tips may be in the chamfer already), then spiral in the
            # plane normal to the axis, pressing lightly; 4. on an entry, push home and verify the depth
            u, v = perpendicular_basis(axis, helper=np.array([0.0, 0.0, 1.0]), fallback=np.array([1.0, 0.0, 0.0]))
            R = self.T_world_tcp_seat[:3, :3]
            centre = contact + cfg.preload * axis
            depth_needed = cfg.verify_fraction * (a_seat - d_c)  # A's travel from touching to seated, roughly
            theta, r, t_search, false_entries = 0.0, 0.0, 0.0, 0
            q_a = arm.joint_positions()
            step_len = cfg.speed * dt * cfg.ik_every

            def pose_at(radius: float, angle: float) -> np.ndarray:
                T = np.eye(4)
                T[:3, :3] = R
                T[:3, 3] = centre + radius * (math.cos(angle) * u + math.sin(angle) * v)
                return T

            press_ticks = int(round(cfg.press_time / (dt * cfg.ik_every)))
            k = 0
            guard = EntryGuard(d_c, cfg.entry_advance, cfg.rearm_travel)
            while r <= self.radius:
                if k >= press_ticks:  # after the press, move along the spiral
                    theta += step_len / max(r, 0.5 * self.pitch)
                    r = self.pitch * theta / (2 * math.pi)
                    guard.travelled(step_len)
                k += 1
                q_b = ik.solve(pose_at(r, theta), q_a)
                if q_b is None:
                    break
                entered = False
                for j in range(1, cfg.ik_every + 1):
                    bad = arm.step(q_a + (j / cfg.ik_every) * (q_b - q_a), g)
                    t_search += dt
                    if bad:
                        return _Outcome(bad, "unstable during the search", q_b)
                    if guard.entered(float(axis @ tcp())):
                        entered = True
                        break
                q_a = q_b
                if not entered:
                    continue
                # push home along the axis, stopping when the TCP stalls
                bad, why = push_home(R, arm.joint_positions())
                R = self.T_world_tcp_seat[:3, :3]
                if bad:
                    return _Outcome(bad, "unstable while pushing", arm.joint_positions())
                advance = float(axis @ tcp()) - d_c
                rolled = ""
                if cfg.jam_advance <= advance < (a_seat - d_c) + cfg.home_margin:
                    # in the holes, stalled short of where the estimate puts the seat (which may itself be off):
                    # rock about the axis while pushing, keeping whatever turn goes deepest
                    best, best_deg = advance, 0.0
                    for deg in cfg.roll_steps_deg:
                        bad, why = roll_and_push(math.radians(deg), R)
                        if bad:
                            return _Outcome(bad, "unstable while rocking", arm.joint_positions())
                        advance = float(axis @ tcp()) - d_c
                        if advance > best + cfg.rock_gain:
                            best, best_deg = advance, deg
                    if best_deg != cfg.roll_steps_deg[-1]:  # end at the turn that went deepest
                        bad, why = roll_and_push(math.radians(best_deg), R)
                        if bad:
                            return _Outcome(bad, "unstable while rocking", arm.joint_positions())
                    advance = float(axis @ tcp()) - d_c
                    rolled = f", rocked (deepest at {best_deg:+.0f} deg about the axis)"
                if self.tip_in_tcp is not None and cfg.jam_advance <= advance < depth_needed:
                    # in the holes and jammed short: A turned in the hand binds its tips; turn it about them
                    # (about both normals of the axis, each way), pushing after each, and end at the deepest
                    best, best_turn = advance, None
                    for about, deg in ((w, d) for d in cfg.pivot_steps_deg for w in (u, v)):
                        bad, why = pivot_and_push(math.radians(deg), about)
                        if bad:
                            return _Outcome(bad, "unstable while pivoting", arm.joint_positions())
                        advance = float(axis @ tcp()) - d_c
                        if advance > best + cfg.rock_gain:
                            best, best_turn = advance, (about, deg)
                        if advance >= depth_needed:
                            best_turn = (about, deg)  # the report names the turn that went in
                            break
                    else:
                        if best_turn is not None:
                            bad, why = pivot_and_push(math.radians(best_turn[1]), best_turn[0])
                            if bad:
                                return _Outcome(bad, "unstable while pivoting", arm.joint_positions())
                    advance = float(axis @ tcp()) - d_c
                    turned = f"{best_turn[1]:+.0f} deg" if best_turn else "none went deeper"
                    rolled += f", pivoted ({turned})"
                if advance >= depth_needed:
                    return settle_here(f"in after {t_search:.1f} s of search at {1000 * r:.1f} mm from the contact point "
                                       f"({false_entries} false entries); push {pushed(why)}{rolled}, {1000 * advance:.1f} mm past the contact")
                # a false entry (A tilted in the hand, a tip caught in a chamfer): back off, go on searching
                false_entries += 1
                if false_entries > cfg.max_false_entries:
                    break
                guard.false_entry()
                back = pose_at(r, theta)
                q_back = ik.solve(back, arm.joint_positions())
                if q_back is None:
                    break
                for _ in range(int(round(cfg.back_off_time / dt))):
                    bad = arm.step(q_back, g)
                    if bad:
                        return _Outcome(bad, "unstable backing off", q_back)
                q_a = q_back
            return settle_here(f"search found no opening within {1000 * r:.1f} mm ({t_search:.1f} s, {false_entries} false entries)"
                               + (": gave up, A would slip in the hand" if false_entries > cfg.max_false_entries else ""))
