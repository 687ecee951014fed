"""Oracle policies: read the true poses. They measure the pipeline's own ceiling, nothing else.

``oracle`` returns the exact poses. ``noisy-oracle`` perturbs each object's
pose by a seeded error of fixed size: a translation of ``noise_m`` in a
uniformly random direction and a rotation of ``noise_rad`` about a uniformly
random axis through the object's mesh centre (so the rotation does not add a
lever-arm translation on top).
"""

from __future__ import annotations

import numpy as np

from ..geometry import axis_angle_to_matrix, invert_pose, make_pose, random_unit_vector
from .base import GroundTruth, Policy, PosePrediction


class OraclePolicy(Policy):
    name = "oracle"
    uses_ground_truth = True

    def __init__(self) -> None:
        self._truth: GroundTruth | None = None

    def observe_ground_truth(self, truth: GroundTruth) -> None:
        self._truth = truth

    def _take_truth(self) -> GroundTruth:
        if self._truth is None:
            raise RuntimeError("oracle: observe_ground_truth() must be called before predict()")
        truth, self._truth = self._truth, None  # one prediction per observation
        return truth

    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray) -> PosePrediction:
        t = self._take_truth()
        return PosePrediction(m_a=invert_pose(t.T_world_a), m_b=invert_pose(t.T_world_b))


def perturb_pose(T_world_x: np.ndarray, center_world: np.ndarray, noise_m: float, noise_rad: float,
                 rng: np.random.Generator) -> np.ndarray:
    """``T_world_x`` moved by ``noise_m`` [m] along a random direction and turned ``noise_rad`` about a random axis through ``center_world``."""
    R = axis_angle_to_matrix(random_unit_vector(rng), noise_rad)
    about_center = make_pose(R, center_world - R @ center_world)
    shift = make_pose(translation=noise_m * random_unit_vector(rng))
    return shift @ about_center @ T_world_x


class NoisyOraclePolicy(OraclePolicy):
    name = "noisy-oracle"

    def __init__(self, noise_m: float, noise_rad: float, seed: int = 0) -> None:
        super().__init__()
        self.noise_m, self.noise_rad = float(noise_m), float(noise_rad)
        self._rng = np.random.default_rng(seed)

    def reseed(self, seed: int) -> None:
        """Per-trial seeding, so a trial's noise does not depend on the trials before it."""
        self._rng = np.random.default_rng([seed, 0xD0153])

    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray) -> PosePrediction:
        t = self._take_truth()
        Ta = perturb_pose(t.T_world_a, t.center_a, self.noise_m, self.noise_rad, self._rng)
        Tb = perturb_pose(t.T_world_b, t.center_b, self.noise_m, self.noise_rad, self._rng)
        return PosePrediction(m_a=invert_pose(Ta), m_b=invert_pose(Tb))
