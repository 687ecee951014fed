"""The policy interface: point clouds in, one pose per object out (docs/design.md, "Pose algebra").

A policy maps the observed world-frame clouds of A and B to, for each object,
``M_X = T_canonical_observed``: the 4x4 transform taking its observed points to
its canonical assembled pose. With B left where it stands, A must move by
``inv(M_B) @ M_A``; equivalently the estimated body poses are
``T_world_X = inv(M_X)``.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from ..geometry import invert_pose


@dataclass(frozen=True)
class PosePrediction:
    """``m_a``, ``m_b``: float64 4x4 transforms from each object's observed (world) frame to canonical."""

    m_a: np.ndarray
    m_b: np.ndarray

    @property
    def T_world_a(self) -> np.ndarray:
        """A's estimated canonical frame in the world."""
        return invert_pose(self.m_a)

    @property
    def T_world_b(self) -> np.ndarray:
        return invert_pose(self.m_b)


@dataclass(frozen=True)
class GroundTruth:
    """What only the oracle policies may see: true body poses and mesh centres (world frame, [m])."""

    T_world_a: np.ndarray
    T_world_b: np.ndarray
    center_a: np.ndarray
    center_b: np.ndarray


class Policy(abc.ABC):
    """A pose policy. ``predict`` sees numpy arrays only: (N,3) world-frame clouds [m]."""

    name: str = "policy"
    #: True only for the oracles, which are handed the ground truth before ``predict``.
    uses_ground_truth: bool = False

    @abc.abstractmethod
    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray) -> PosePrediction:
        """Poses taking each observed cloud to canonical."""

    def reseed(self, seed: int) -> None:
        """Called with the trial seed before each trial; policies with their own randomness reseed here."""
        return None  # deterministic policies need nothing

    def observe_ground_truth(self, truth: GroundTruth) -> None:  # pragma: no cover - oracle only
        raise TypeError(f"policy {self.name!r} does not take ground truth")
