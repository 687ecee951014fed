"""A task as frozen dataclasses: what ``tasks/<name>.toml`` declares, in SI units (metres, radians, seconds)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError, UnknownNameError
from ..families import ObjectPair, generate_pair
from ..outputs import MAX_COMPONENT, path_component

if TYPE_CHECKING:
    from ..meshpairs.pair import PairSource

MOUNTS = ("table", "wall")

Range = tuple[float, float]


# Physical ranges of what a task file can hold, SI units (the file writes mm and deg)
MAX_WORKSPACE = 1.5  # [m] from the robot's base along any axis: a UR5e reaches 0.85 m
MAX_TRANSLATION_TOLERANCE = 0.05  # [m]
MAX_ROTATION_TOLERANCE = math.radians(45.0)  # [rad]
MAX_SETTLE_TIME = 10.0  # [s]
MAX_PENETRATION = 0.02  # [m]
MAX_NOSLIP_ITERATIONS = 100
MIN_SEARCH_PITCH = 1e-4  # [m]
_DEG = 180.0 / math.pi  # shown as the file writes angles


def _check_value(key: str, value: object, lo: float, hi: float, unit: str = "", open_lo: bool = False,
                 scale: float = 1.0) -> float:
    """``value`` (SI) as a float in ``lo..hi`` (``(lo, hi]`` with ``open_lo``), else ConfigError naming the task
    file's ``key`` with the value and the range shown as the file writes them (times ``scale``, in ``unit``)."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and (lo < value <= hi if open_lo else lo <= value <= hi):
        return float(value)
    shown = f"({lo * scale:g}, {hi * scale:g}]" if open_lo else f"{lo * scale:g}..{hi * scale:g}"
    given = f"{value * scale:g}" if ok else repr(value)
    raise ConfigError(f"{key} = {given}: must be a finite number in {shown}{' ' + unit if unit else ''}")


def _check_range(key: str, value: object, lo: float, hi: float, unit: str = "", scale: float = 1.0) -> tuple[float, float]:
    """``value`` (SI) as a (low, high) pair inside ``lo..hi`` with low <= high, else ConfigError naming ``key``."""
    if not (isinstance(value, (tuple, list)) and len(value) == 2):
        raise ConfigError(f"{key} = {value!r}: expected [low, high]")
    a, b = (_check_value(key, v, lo, hi, unit, scale=scale) for v in value)
    if a > b:
        raise ConfigError(f"{key} = [{a * scale:g}, {b * scale:g}]: low is above high")
    return a, b


@dataclass(frozen=True)
class InitialPoseSpec:
    """Ranges of a trial's random initial pose (world frame, [m] and [rad]).

    Table mount: B at (b_x, b_y) with yaw b_yaw. Wall mount: the wall plane is
    x = wall_x, B at (b_y, b_z) on it, turned by b_roll about the wall normal.
    A's support (table or stand) at (a_x, a_y) with yaw a_yaw.
    """

    b_x: Range = (0.5, 0.6)
    b_y: Range = (-0.3, -0.12)
    b_z: Range = (0.0, 0.0)
    b_yaw: Range = (0.0, 0.0)
    b_roll: Range = (0.0, 0.0)
    wall_x: float = 0.72
    a_x: Range = (0.38, 0.52)
    a_y: Range = (0.1, 0.28)
    a_yaw: Range = (0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("b_x", "b_y", "b_z", "a_x", "a_y"):  # positions in the robot's workspace, not light-years away
            _check_range(f"initial_pose.{name}", getattr(self, name), -MAX_WORKSPACE, MAX_WORKSPACE, "m")
        for name in ("b_yaw", "b_roll", "a_yaw"):
            _check_range(f"initial_pose.{name}_deg", getattr(self, name), -2 * math.pi, 2 * math.pi, "deg", scale=_DEG)
        _check_value("initial_pose.wall_x", self.wall_x, 0.0, MAX_WORKSPACE, "m")


@dataclass(frozen=True)
class SuccessSpec:
    """Success tolerances: A's pose relative to B against assembled (modulo A's symmetry), the settling
    time, and ``criteria``, the family's own thresholds (an instance of its ``Criteria`` dataclass)."""

    max_translation: float  # [m]
    max_rotation: float  # [rad]
    settle_time: float  # [s] of settling after release before the check
    criteria: Any
    rests_on_b: bool = False  # also require A to touch B and nothing else, none deeper than max_penetration (eval/checks.py)
    max_penetration: float = 0.003  # [m]

    def __post_init__(self) -> None:
        # a tolerance past these makes the check vacuous (a lid 10 cm off its cup "assembled"); a settle time past
        # them makes a trial simulate for hours
        _check_value("success.max_translation_mm", self.max_translation, 0.0, MAX_TRANSLATION_TOLERANCE, "mm", True, 1000.0)
        _check_value("success.max_rotation_deg", self.max_rotation, 0.0, MAX_ROTATION_TOLERANCE, "deg", True, _DEG)
        _check_value("success.settle_s", self.settle_time, 0.0, MAX_SETTLE_TIME, "s")
        _check_value("success.max_penetration_mm", self.max_penetration, 0.0, MAX_PENETRATION, "mm", True, 1000.0)
        if not isinstance(self.rests_on_b, bool):
            raise ConfigError(f"success.rests_on_b = {self.rests_on_b!r}: expected true or false")


@dataclass(frozen=True)
class PhysicsSpec:
    """Per-task solver settings on top of the robot model's options."""

    noslip_iterations: int = 0  # > 0 stops held/inserted parts from creeping (costs step time)

    def __post_init__(self) -> None:
        n = self.noslip_iterations
        if not isinstance(n, int) or isinstance(n, bool) or not 0 <= n <= MAX_NOSLIP_ITERATIONS:
            raise ConfigError(f"physics.noslip_iterations = {n!r}: expected an integer in 0..{MAX_NOSLIP_ITERATIONS}")


SEARCH_PATTERNS = ("spiral", "peck")  # how a guarded insertion searches (control/insertion/: the strategies registered as search patterns)


@dataclass(frozen=True)
class InsertionSpec:
    """How A goes in. ``search_radius`` 0: the planned straight line, stiff. > 0: a compliant, guarded
    insertion that, when A meets B short of the estimated seat, searches the plane normal to the
    insertion axis out to ``search_radius`` [m] until A drops in: the search a real arm runs when the
    fit is tighter than its pose estimate (docs/design.md, "Insertion"). ``search_pattern``:

    * ``spiral`` (pins in holes): slides A over B's face along an Archimedean spiral of pitch
      ``search_pitch`` [m], pressing lightly, until the tips drop in;
    * ``peck`` (a lid's lip into a rim, a cap onto a neck): lifts A off, steps to the next point of
      that spiral (points ``search_pitch`` apart) and lowers it again under force guard, until it goes
      down past the contact: no dragging over the rim, which would turn a lid held by its knob in the hand.

    ``seek_depth`` > 0 [m]: when A reaches the estimated seat without touching anything, it goes on,
    compliant and under force guard, up to this far past it until it touches, and is released there: the
    depth at which A sits in B (a stem on a vase's floor) is the estimate's least certain coordinate, and
    contact measures it. With ``search_radius`` 0 the way to the seat stays the stiff straight line.
    """

    search_radius: float = 0.0  # [m], 0..0.05
    search_pitch: float = 0.001  # [m], (0, 0.05]
    search_pattern: str = "spiral"  # one of SEARCH_PATTERNS
    seek_depth: float = 0.0  # [m], 0..0.05

    @property
    def guarded(self) -> bool:
        """True when the plan ends with the guarded insertion (a search, a seek or both) instead of a stiff line."""
        return self.search_radius > 0 or self.seek_depth > 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.search_radius <= 0.05:
            raise ConfigError(f"insertion search_radius {self.search_radius!r} m: must be in 0..0.05 m")
        if not MIN_SEARCH_PITCH <= self.search_pitch <= 0.05:  # a finer pitch makes a search of a million points
            raise ConfigError(f"insertion search_pitch {self.search_pitch!r} m: must be in {MIN_SEARCH_PITCH:g}..0.05 m")
        if self.search_pattern not in SEARCH_PATTERNS:
            raise UnknownNameError("insertion search_pattern", str(self.search_pattern), SEARCH_PATTERNS)
        if not 0.0 <= self.seek_depth <= 0.05:
            raise ConfigError(f"insertion seek_depth {self.seek_depth!r} m: must be in 0..0.05 m")


@dataclass(frozen=True)
class TaskSpec:
    """One task: a family, its shape ranges, the shape split, initial poses, success, physics, insertion."""

    name: str
    description: str
    family: str
    mount: str
    shape_ranges: Mapping[str, Range]
    train_seeds: Sequence[int]  # a range of shape seeds; for a mesh task, indices into pairs.names
    test_seeds: Sequence[int]
    success: SuccessSpec
    initial_pose: InitialPoseSpec = field(default_factory=InitialPoseSpec)
    physics: PhysicsSpec = field(default_factory=PhysicsSpec)
    insertion: InsertionSpec = field(default_factory=InsertionSpec)
    path: Path | None = None
    sha256: str | None = None  # of the file's bytes as read: a resumed run checks it has not changed
    pairs: PairSource | None = None  # a mesh task's pair folders (docs/guides/own_objects.md, "Mesh pairs"); None: generated pairs

    def __post_init__(self) -> None:
        # a task's name becomes part of file names (videos, results, caches): it must be one safe component
        if not isinstance(self.name, str) or path_component(self.name) != self.name:
            raise ConfigError(f"task name = {self.name!r}: expected letters, digits and _ . + - (not starting with . or -), "
                              f"at most {MAX_COMPONENT} characters")

    def make_pair(self, shape_seed: int) -> ObjectPair:
        """The pair of this task's family for ``shape_seed``, its shape drawn from ``shape_ranges``; for a mesh task,
        the pair in the folder ``pairs.names[shape_seed]``."""
        if self.pairs is not None:
            return self.pairs.load(shape_seed, self.name, self.mount)
        return generate_pair(self.family, shape_seed, self.shape_ranges, task=self.name)
