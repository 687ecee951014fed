"""The protocol every insertion strategy follows, the registry strategies join where they are defined, and what
an insertion did, as data: one :class:`StrategyOutcome` per strategy that ran, in one :class:`InsertionOutcome`.
The trial's prose detail is rendered from these (each strategy describes its own outcome), and a results file
stores them (:meth:`InsertionOutcome.to_json`). Distances [m], times [s], turns [deg]; NaN (null in JSON) where a
figure is undefined.

A strategy is a small class: :meth:`InsertionStrategy.run` drives :class:`~.motion.InsertionMotion` from
where the last strategy left A (``contact``: where A first touched B, or None) and returns a typed
:class:`~.outcome.StrategyOutcome`; :meth:`InsertionStrategy.describe` renders that outcome as the sentence
a trial's detail carries.
"""

from __future__ import annotations

import abc
import math
from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar

import numpy as np

from ...errors import ConfigError, UnknownNameError
from .motion import InsertionMotion

NAN = float("nan")

#: Why a strategy stopped without going in.
GIVE_UP_REASONS = (
    "contact",  # the straight line met B short of the estimated seat: a search takes over
    "radius",  # the search covered its whole radius
    "ik",  # no IK solution to go on
    "false_entries",  # too many pushes that did not go deep: A would slip in the hand
    "no_contact",  # the seek went its whole depth and touched nothing
    "no_deeper",  # no turn went deep enough
)
#: How a push home ended.
PUSH_ENDS = ("stall", "ik", "target")


@dataclass(frozen=True)
class StrategyOutcome:
    """What one strategy did (:class:`~.base.InsertionStrategy`); the fields a strategy has no use for keep
    their defaults."""

    strategy: str  # the registered name of the strategy that ran
    went_in: bool  # it ended with A in (seated, pushed home or verified deep enough), as far as the arm can tell
    tries: int = 0  # moves it tried: pecks, entries of the spiral (false ones included), turns
    # [m] where it went in or ended: off the planned line (peck), off the first contact point (spiral); the seek:
    # how far past the seat it was allowed to go
    where: float = NAN
    advance: float = NAN  # [m] along the axis past the first contact when it ended (NaN: A touched nothing)
    past_seat: float = NAN  # [m] along the axis beyond the estimated seat when it ended (straight line)
    travel: float = NAN  # [m] it moved A along the axis (the seek)
    push: str | None = None  # how its last push home ended: one of PUSH_ENDS, None without a push
    turn_deg: float | None = None  # [deg] the turn it ended at (roll, pivot, tilt); None: no turn went deeper
    elapsed: float = 0.0  # [s] of simulated search
    false_entries: int = 0  # entries whose push did not go deep enough (spiral)
    guarded: bool = True  # the straight line watched for contact (False: the stiff place of a task without a search)
    gave_up: str | None = None  # why it stopped without going in: one of GIVE_UP_REASONS
    unstable: str | None = None  # why physics blew up while it ran (the step then raises)
    unstable_while: str | None = None  # what it was doing then, in words ("during the search")
    recoveries: tuple[StrategyOutcome, ...] = ()  # the jam recoveries (roll, pivot, tilt) it ran at its last entry

    def __post_init__(self) -> None:
        if self.gave_up is not None and self.gave_up not in GIVE_UP_REASONS:
            raise ConfigError(f"StrategyOutcome.gave_up={self.gave_up!r}: one of {', '.join(GIVE_UP_REASONS)}")
        if self.push is not None and self.push not in PUSH_ENDS:
            raise ConfigError(f"StrategyOutcome.push={self.push!r}: one of {', '.join(PUSH_ENDS)}")

    def describe(self) -> str:
        """The strategy's own sentence about this outcome."""
        return get_strategy(self.strategy).describe(self)

    def to_json(self) -> dict[str, Any]:
        """A plain mapping (NaN as None), :meth:`from_json`'s input."""
        out = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(self).items() if k != "recoveries"}
        out["recoveries"] = [r.to_json() for r in self.recoveries]
        return out

    @classmethod
    def from_json(cls, d: object, where: str = "insertion step") -> StrategyOutcome:
        """Read :meth:`to_json`'s mapping back; :class:`ConfigError` names a missing, unknown or mistyped field."""
        if not isinstance(d, dict):
            raise ConfigError(f"{where} = {d!r}: expected a mapping")
        names = {f.name: f for f in fields(cls)}
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ConfigError(f"{where} has unknown field {unknown[0]!r} (valid: {', '.join(names)})")
        for key in ("strategy", "went_in"):
            if key not in d:
                raise ConfigError(f"{where} is missing {key!r}")
        kw: dict[str, Any] = {}
        for key, v in d.items():
            kw[key] = _field_value(key, v, where)
        return cls(**kw)


def _field_value(key: str, v: object, where: str) -> Any:
    bad = ConfigError(f"{where}.{key} = {v!r}: wrong type")
    if key == "recoveries":
        if not isinstance(v, list):
            raise bad
        return tuple(StrategyOutcome.from_json(r, f"{where}.recoveries[{i}]") for i, r in enumerate(v))
    if key in ("went_in", "guarded"):
        if not isinstance(v, bool):
            raise bad
        return v
    if key in ("tries", "false_entries"):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise bad
        return v
    if key in ("strategy", "push", "gave_up", "unstable", "unstable_while"):
        if not (isinstance(v, str) or (v is None and key != "strategy")):
            raise bad
        return v
    if v is None:
        return None if key == "turn_deg" else NAN
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise bad
    return float(v)


@dataclass(frozen=True)
class InsertionOutcome:
    """The whole insertion: the strategies that ran, in order, and what ended it."""

    steps: tuple[StrategyOutcome, ...]
    contact_to_seat: float = NAN  # [m] from A's first contact to the estimated seat along the axis (NaN: no contact)
    unstable: str | None = None  # physics blew up: the step raises :class:`~..trajectory.Unstable` with this
    unstable_while: str | None = None  # what the routine was doing then ("during the search"); None: while releasing

    @property
    def final(self) -> StrategyOutcome:
        """The strategy that ended the insertion."""
        return self.steps[-1]

    @property
    def went_in(self) -> bool:
        return self.unstable is None and self.final.went_in

    @property
    def note(self) -> str:
        """The prose the trial's detail carries: the strategies' own sentences, or what was unstable."""
        if self.unstable_while is not None:
            return f"unstable {self.unstable_while}"
        return "; ".join(s for s in (step.describe() for step in self.steps) if s)

    def __str__(self) -> str:
        return f"insertion: {self.note}"

    def to_json(self) -> dict[str, Any]:
        return {"steps": [s.to_json() for s in self.steps],
                "contact_to_seat": None if math.isnan(self.contact_to_seat) else self.contact_to_seat,
                "unstable": self.unstable, "unstable_while": self.unstable_while}

    @classmethod
    def from_json(cls, d: object, where: str = "insertion") -> InsertionOutcome:
        if not isinstance(d, dict) or set(d) != {"steps", "contact_to_seat", "unstable", "unstable_while"}:
            raise ConfigError(f"{where} = {d!r}: expected a mapping of steps, contact_to_seat, unstable, unstable_while")
        steps = d["steps"]
        if not isinstance(steps, list) or not steps:
            raise ConfigError(f"{where}.steps = {steps!r}: expected a non-empty list")
        c = d["contact_to_seat"]
        if c is not None and (isinstance(c, bool) or not isinstance(c, int | float) or not math.isfinite(c)):
            raise ConfigError(f"{where}.contact_to_seat = {c!r}: expected a finite number or null")
        for key in ("unstable", "unstable_while"):
            if d[key] is not None and not isinstance(d[key], str):
                raise ConfigError(f"{where}.{key} = {d[key]!r}: expected a string or null")
        return cls(steps=tuple(StrategyOutcome.from_json(s, f"{where}.steps[{i}]") for i, s in enumerate(steps)),
                   contact_to_seat=NAN if c is None else float(c), unstable=d["unstable"], unstable_while=d["unstable_while"])


@dataclass(frozen=True)
class Contact:
    """Where A first met B on the straight line: the TCP's position (3,) [m] and its depth along the axis [m]."""

    point: np.ndarray
    depth: float

    def advance(self, motion: InsertionMotion) -> float:
        """How far [m] the TCP is now past this contact along the axis."""
        return motion.depth() - self.depth

    def depth_needed(self, motion: InsertionMotion) -> float:
        """The advance [m] that verifies an entry: ``verify_fraction`` of the contact-to-seat distance."""
        return motion.cfg.verify_fraction * (motion.seat_depth - self.depth)


class InsertionStrategy(abc.ABC):
    """One way of moving A towards its seat under the arm's own sensing."""

    name: ClassVar[str]
    #: a task file's ``[insertion] search_pattern`` may name it (tasks/spec.py's SEARCH_PATTERNS)
    search_pattern: ClassVar[bool] = False

    @abc.abstractmethod
    def run(self, motion: InsertionMotion, contact: Contact | None) -> StrategyOutcome:
        """Drive the arm from where A is now; the outcome's ``unstable`` is set when physics blew up."""

    @classmethod
    @abc.abstractmethod
    def describe(cls, outcome: StrategyOutcome) -> str:
        """The sentence (lengths in mm) a trial's detail carries for ``outcome``; empty when it adds nothing."""


_STRATEGIES: dict[str, type[InsertionStrategy]] = {}


def register_strategy(cls: type[InsertionStrategy]) -> type[InsertionStrategy]:
    """Class decorator: register a strategy under ``cls.name`` (an identifier, defined once)."""
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name.isidentifier():
        raise ConfigError(f"insertion strategy {cls.__qualname__}: `name` must be an identifier string, got {name!r}")
    if name in _STRATEGIES and _STRATEGIES[name] is not cls:
        raise ConfigError(f"insertion strategy {name!r} is defined twice: {_STRATEGIES[name].__module__} and {cls.__module__}")
    _STRATEGIES[name] = cls
    return cls


def get_strategy(name: str) -> type[InsertionStrategy]:
    """The strategy registered as ``name`` (the package imports every strategy's module); an unknown name lists
    the valid ones."""
    if name not in _STRATEGIES:
        raise UnknownNameError("insertion strategy", name, _STRATEGIES)
    return _STRATEGIES[name]


def strategy_names(search_patterns_only: bool = False) -> tuple[str, ...]:
    """The registered strategies' names (only those a task file may choose as its search pattern, if asked)."""
    return tuple(sorted(n for n, c in _STRATEGIES.items() if c.search_pattern or not search_patterns_only))


def mm(v: float) -> float:
    """[m] -> [mm], for the prose."""
    return 1000.0 * v
