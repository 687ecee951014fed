"""A task as frozen dataclasses: what ``tasks/<name>.toml`` declares, in SI units (metres, radians, seconds)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError, UnknownNameError
from ..families import ObjectPair, generate_pair

if TYPE_CHECKING:
    from ..meshpairs.pair import PairSource

MOUNTS = ("table", "wall")

Range = tuple[float, float]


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


@dataclass(frozen=True)
class PhysicsSpec:
    """Per-task solver settings on top of the robot model's options."""

    noslip_iterations: int = 0  # > 0 stops held/inserted parts from creeping (costs step time)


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
        if not 0.0 < self.search_pitch <= 0.05:
            raise ConfigError(f"insertion search_pitch {self.search_pitch!r} m: must be in (0, 0.05] m")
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

    def make_pair(self, shape_seed: int) -> ObjectPair:
        """The pair of this task's family for ``shape_seed``, its shape drawn from ``shape_ranges``; for a mesh task,
        the pair in the folder ``pairs.names[shape_seed]``."""
        if self.pairs is not None:
            return self.pairs.load(shape_seed, self.name, self.mount)
        return generate_pair(self.family, shape_seed, self.shape_ranges, task=self.name)
