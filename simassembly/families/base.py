"""A task family's interface (:class:`Family`) and what its generator produces (:class:`ObjectPair`).

A family is one module in this package (docs/guides/own_objects.md, "Task families"): a :class:`Family`
subclass decorated with :func:`simassembly.families.register_family`, holding

* ``shape_keys``: its generator's parameter names, in the order they are drawn (their ranges come
  from the task file's ``[shape]`` table alone);
* ``Features``: a frozen dataclass of the named lengths its success predicate reads;
* ``Criteria``: a frozen dataclass of its success thresholds (the task file's ``[success]`` keys
  beyond the generic ones; a field whose ``metadata["unit"]`` is ``"mm"`` or ``"deg"`` is written
  in the file with that suffix and held in metres or radians);
* ``generate(params, shape_seed)`` and ``check(T_b_a, pair, criteria)``, both abstract: a family
  without its physical predicate cannot be registered.

Frames
------
Both parts' meshes are expressed in one *canonical assembled frame* (the
paper's canonical pose): the assembled pair rests on the XY plane with its
lowest point at z=0 and +Z through the geometric centre of B's base. Plug is
the exception: the socket's back lies on the wall plane y=0, A inserts along
-y. Each part's MuJoCo body frame *is* this canonical frame, so a part's body
pose ``T_world_part`` is the pose a policy must recover, and assembled means
``T_world_a == T_world_b``.

TCP frame (shared with ``simassembly.sim.robot``): origin midway between the
finger pads' inner faces, +z the approach direction (out of the flange,
towards the object), +y along the closing line (pad to pad), x = y cross z.
A parallel-jaw grasp is unchanged by a 180-degree turn about z; the planner
adds that equivalent itself.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import trimesh

from ..geometry import Symmetry


@dataclass(frozen=True)
class Part:
    """One rigid object (or a static prop) with its meshes in the canonical assembled frame.

    ``collision``: convex pieces (each a watertight convex trimesh) that MuJoCo
    collides; ``None`` means "run CoACD on ``mesh``" (cached, see
    ``simassembly.families.collision``). ``mass`` [kg], ``friction``: sliding
    friction coefficient, ``rgba`` colour. ``piece_friction``: one coefficient per
    ``collision`` piece instead (e.g. a socket whose hole walls grip like contact
    springs while its face is smooth plastic); MuJoCo takes the larger of two geoms',
    unless ``piece_priority`` makes one piece's friction win its contacts.
    """

    name: str
    mesh: trimesh.Trimesh
    mass: float
    friction: float = 0.8
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
    collision: tuple[trimesh.Trimesh, ...] | None = None
    piece_friction: tuple[float, ...] | None = None
    piece_priority: tuple[int, ...] | None = None  # MuJoCo geom priority: the higher one's friction wins a contact

    def __post_init__(self) -> None:
        for name in ("piece_friction", "piece_priority"):
            v = getattr(self, name)
            if v is not None and (self.collision is None or len(v) != len(self.collision)):
                raise ValueError(f"part {self.name}: {name} needs one value per collision piece")


@dataclass(frozen=True)
class Grasp:
    """A grasp on A: ``T_a_tcp`` places the TCP frame in A's canonical frame.

    ``width`` [m] is the object's width between the pads at this grasp; the
    planner opens to ``width + pre_grasp_margin`` before closing.
    """

    T_a_tcp: np.ndarray
    width: float


@dataclass(frozen=True)
class RestPose:
    """A way A starts a trial: ``T_support_a`` places A's canonical frame on its support.

    The support frame sits on the tabletop (z=0 is the table surface) and is
    given a random position and yaw by the scene. With ``stand`` set, the
    stand (a static prop, its mesh in the support frame) is placed there too
    and A rests on it, e.g. a bread slice standing in a rack.
    """

    T_support_a: np.ndarray
    stand: Part | None = None


@dataclass(frozen=True)
class PlanOutline:
    """What a family's A looks like from above, in every rest pose: a rectangle whose sides run along canonical axes.

    Category-level knowledge, as a symmetry is: it holds for every shape the task's ranges can draw, and a pose
    policy may use it with nothing but the clouds (docs/design.md, "Estimate refinement").

    ``side_axis``: the canonical axis (0, 1, 2 for x, y, z) that lies horizontal in every rest pose, along one
    pair of the rectangle's sides. ``side_is_long``: that side is never the shorter one, so a footprint seen
    clearly longer than wide tells which way the axis runs (up to its sign). ``centred``: the vertical plane
    through the canonical origin along ``side_axis`` is a mirror plane of A, so the origin lies on the
    rectangle's centre line.
    """

    side_axis: int
    side_is_long: bool
    centred: bool

    def __post_init__(self) -> None:
        if isinstance(self.side_axis, bool) or self.side_axis not in (0, 1, 2):
            raise ValueError(f"PlanOutline.side_axis={self.side_axis!r}: expected 0, 1 or 2 (canonical x, y, z)")


@dataclass(frozen=True)
class ObjectPair:
    """One generated pair: B (receiver) and A (fitting part), assembled, with robot annotations.

    ``insertion_axis``: unit vector in the canonical frame along which A moves
    in its last approach (cup/flower/bread: (0,0,-1); plug: (0,-1,0)).
    ``features``: an instance of the family's ``Features`` dataclass: the lengths
    its physical success check reads, e.g. ``slot_top_z`` [m].
    ``params``: the sampled generator parameters, for reports.
    """

    task: str
    shape_seed: int
    a: Part
    b: Part
    symmetry_a: Symmetry
    symmetry_b: Symmetry
    grasps: tuple[Grasp, ...]
    rest_poses: tuple[RestPose, ...]
    insertion_axis: np.ndarray
    features: Any = None
    params: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class NoCriteria:
    """A family whose predicate needs no threshold of its own (its geometry decides)."""


class Family(abc.ABC):
    """One task family: the generator of its pairs and its physical success predicate.

    Subclasses set the class attributes and implement both methods; they are registered
    (and instantiated once) by :func:`simassembly.families.register_family`.
    """

    name: ClassVar[str]
    shape_keys: ClassVar[tuple[str, ...]]
    Features: ClassVar[type]
    Criteria: ClassVar[type] = NoCriteria

    @abc.abstractmethod
    def generate(self, params: Mapping[str, float], shape_seed: int) -> ObjectPair:
        """The pair for the sampled ``params`` (one value per ``shape_keys`` entry, [m] unless the
        module says otherwise); ``shape_seed`` is recorded on the pair and seeds nothing else."""

    @abc.abstractmethod
    def check(self, T_b_a: np.ndarray, pair: ObjectPair, criteria: Any) -> str | None:
        """The family's physical condition on A's pose in B's frame ``T_b_a`` (4x4): ``None`` when
        it holds, else ``"reason: detail"`` (the reason is a trial's failure name)."""

    def plan_outline(self, shape_ranges: Mapping[str, tuple[float, float]]) -> PlanOutline | None:
        """A's outline from above for every shape of ``shape_ranges`` (the task's ``[shape]`` table), or ``None``
        when the family promises none (the default)."""
        return None
