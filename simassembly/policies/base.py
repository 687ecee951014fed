"""The policy interface: point clouds in, one pose per object out (docs/design.md, "Pose algebra").

A policy maps the observed world-frame clouds of A and B to, for each object,
``M_X = T_canonical_observed``: the 4x4 transform taking its observed points to
its canonical assembled pose. With B left where it stands, A must move by
``inv(M_B) @ M_A``; equivalently the estimated body poses are
``T_world_X = inv(M_X)``.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import PolicyError
from ..geometry import invert_pose

RIGID_TOLERANCE = 1e-4  # max |R^T R - I| entry and |det R - 1| of a returned rotation


def check_rigid(M: np.ndarray, what: str) -> np.ndarray:
    """``M`` as a float64 4x4 rigid transform, or :class:`PolicyError` saying what is wrong with it."""
    try:
        M = np.array(M, dtype=np.float64)
    except (TypeError, ValueError):
        raise PolicyError(f"{what} is not a numeric array") from None
    if M.shape != (4, 4):
        raise PolicyError(f"{what} has shape {M.shape}, expected (4, 4)")
    if not np.all(np.isfinite(M)):
        raise PolicyError(f"{what} holds NaN or Inf")
    R = M[:3, :3]
    err = max(float(np.abs(R.T @ R - np.eye(3)).max()), abs(float(np.linalg.det(R)) - 1.0))
    if err > RIGID_TOLERANCE or not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0], atol=RIGID_TOLERANCE):
        raise PolicyError(f"{what} is not a rigid transform (rotation off orthonormal by {err:.2g}, last row {M[3].tolist()})")
    return M


@dataclass(frozen=True)
class PosePrediction:
    """``m_a``, ``m_b``: float64 4x4 rigid transforms from each object's observed (world) frame to canonical.

    Validated when made: anything but a finite rigid transform raises :class:`PolicyError`, so a trial
    never plans with a NaN or a shear.
    """

    m_a: np.ndarray
    m_b: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "m_a", check_rigid(self.m_a, "M_A"))
        object.__setattr__(self, "m_b", check_rigid(self.m_b, "M_B"))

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
    """A pose policy: the API an outside model implements (docs/guides/own_policy.md, "Adding a policy").

    Inputs of :meth:`predict`: ``cloud_a``, ``cloud_b``, float64 arrays of shape (N, 3), the points the
    scene's depth cameras saw of A and of B, in the world frame [m] (tabletop z = 0, robot base at the
    origin), segmented per object, outlier-filtered and resampled to N points (N = 1024 for ``run``).
    Output: a :class:`PosePrediction` with ``M_A`` and ``M_B``, each the 4x4 rigid transform taking that
    object's observed points to its canonical assembled pose (the estimated body pose is ``inv(M_X)``).
    What a policy may not see: the simulator (no MjModel/MjData), the true poses, the shapes' parameters
    or meshes. Only the built-in oracles (``uses_ground_truth``) are handed the truth, to measure the
    pipeline's ceiling; a plugin or a served policy that claims it is refused.

    :meth:`reseed` is called with the trial seed before each trial, so a policy with randomness of its
    own repeats a trial exactly. :meth:`predict_batch` may be overridden by a policy that is faster on
    many pairs at once; the default calls :meth:`predict` per pair. :meth:`close` releases resources
    (a server connection) at the end of a run.
    """

    name: str = "policy"
    #: True only for the oracles, which are handed the ground truth before ``predict``.
    uses_ground_truth: bool = False
    #: What identifies the model behind the policy (a checkpoint's SHA-256, a server's report); recorded in
    #: results files, and ``--resume`` refuses to mix trials of two fingerprints.
    fingerprint: str | None = None

    @abc.abstractmethod
    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray) -> PosePrediction:
        """Poses taking each observed cloud to canonical."""

    def predict_batch(self, clouds: Sequence[tuple[np.ndarray, np.ndarray]]) -> list[PosePrediction]:
        """:meth:`predict` for each ``(cloud_a, cloud_b)`` pair, in order."""
        return [self.predict(a, b) for a, b in clouds]

    def reseed(self, seed: int) -> None:
        """Called with the trial seed before each trial; policies with their own randomness reseed here."""
        return None  # deterministic policies need nothing

    def close(self) -> None:
        """Release what the policy holds (connections, threads); called once when a run ends."""
        return None

    def observe_ground_truth(self, truth: GroundTruth) -> None:  # pragma: no cover - oracle only
        raise TypeError(f"policy {self.name!r} does not take ground truth")
