"""The guarded insertion's settings, shared by every strategy (``SearchConfig``).

Distances [m], speeds [m/s], times [s], angles [deg].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ...errors import ConfigError


@dataclass(frozen=True)
class SearchConfig:
    """How the compliant search moves and what it counts as contact, entry, stall and jam (the package
    docstrings of :mod:`.guarded`, :mod:`.spiral` and :mod:`.peck` walk through the steps they govern)."""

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
        for name in ("roll_steps_deg", "tilt_steps_deg", "pivot_steps_deg"):
            v = getattr(self, name)
            if not isinstance(v, tuple) or not all(isinstance(d, int | float) and not isinstance(d, bool) and math.isfinite(d) for d in v):
                raise ConfigError(f"SearchConfig.{name}={v!r}: must be a tuple of finite angles [deg]")
