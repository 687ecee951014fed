"""The estimate refinement: the pipeline stage between the policy and the planner.

A policy's estimate is refined with what the category and the cell say about the objects, whatever the policy
(learned, plugin, served) or its checkpoint, before any grasp is planned:

1. *Outline* (:mod:`.outline`): where the family promises a straight-sided footprint, A's estimate turns
   about the vertical onto the sides of its observed cloud's outline seen from above (needs A's cloud).
2. *Placement prior* (:mod:`.initial_pose`): the estimates are held to the orientations the cell gives the
   objects (A on its rest pose, B upright or flush on the wall); a tilt the support rules out would tilt the
   grasp or the insertion.

:func:`refine_estimate` takes a typed :class:`RefinementInput` and returns a typed :class:`RefinedEstimate`;
the trial (``eval/trial.py``) runs it as its ``refine`` stage. Poses are ``T_world_obj`` 4x4 [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..families.base import ObjectPair
from .initial_pose import hold_to_placement
from .outline import refine_by_outline, task_outline
from .spec import TaskSpec


@dataclass(frozen=True)
class RefinementConfig:
    """Which refinements run."""

    outline: bool = True  # turn A's estimate onto its outline, where the family promises one (needs A's cloud)
    placement_prior: bool = True  # hold the estimates to the orientations the cell's supports allow

    def __post_init__(self) -> None:
        for name in ("outline", "placement_prior"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"RefinementConfig.{name}={getattr(self, name)!r}: must be true or false")


@dataclass(frozen=True)
class RefinementInput:
    """The policy's estimate and what the cameras saw of A ((N, 3) world [m]; None or empty: nothing seen,
    e.g. an oracle's trial, and the outline stands aside)."""

    T_world_a: np.ndarray
    T_world_b: np.ndarray
    cloud_a: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("T_world_a", "T_world_b"):
            T = np.asarray(getattr(self, name))
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ConfigError(f"RefinementInput.{name}: expected a finite 4x4 pose, got shape {T.shape}")
        if self.cloud_a is not None and (np.ndim(self.cloud_a) != 2 or np.shape(self.cloud_a)[1] != 3):
            raise ConfigError(f"RefinementInput.cloud_a: expected (N, 3) points [m], got shape {np.shape(self.cloud_a)}")


@dataclass(frozen=True)
class RefinedEstimate:
    """The estimate the planner plans with."""

    T_world_a: np.ndarray
    T_world_b: np.ndarray
    outline_turn: float | None = None  # [rad] the outline's turn of A about the vertical; None: it did not act

    @property
    def outline_turn_deg(self) -> float:
        """The outline's turn [deg]; NaN where it did not act (the trial's ``outline_turn_deg``)."""
        return float("nan") if self.outline_turn is None else math.degrees(self.outline_turn)


def refine_estimate(task: TaskSpec, pair: ObjectPair, estimate: RefinementInput,
                    config: RefinementConfig | None = None) -> RefinedEstimate:
    """The outline, then the placement prior, as ``config`` asks (module docstring)."""
    cfg = config or RefinementConfig()
    T_a, T_b, turn = estimate.T_world_a, estimate.T_world_b, None
    outline = task_outline(task) if cfg.outline and estimate.cloud_a is not None else None
    if outline is not None:
        refined = refine_by_outline(estimate.cloud_a, T_a, outline)
        if refined is not None:
            T_a, turn = refined
    if cfg.placement_prior:
        T_a, T_b = hold_to_placement(task, pair, T_a, T_b)
    return RefinedEstimate(T_a, T_b, turn)
