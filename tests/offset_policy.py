"""A test policy shared by the insertion tests: the truth, with B's estimate moved by a fixed offset."""

from __future__ import annotations

from simassembly.geometry import invert_pose, make_pose
from simassembly.policies.base import Policy, PosePrediction


class BOffsetPolicy(Policy):
    """Reports A exactly and B shifted by ``offset`` [m] (world frame), so A is placed that far off its seat."""

    name = "b-offset"
    uses_ground_truth = True

    def __init__(self, offset):
        self.offset = offset

    def observe_ground_truth(self, truth):
        self.truth = truth

    def predict(self, cloud_a, cloud_b):
        T_world_b = make_pose(translation=self.offset) @ self.truth.T_world_b
        return PosePrediction(m_a=invert_pose(self.truth.T_world_a), m_b=invert_pose(T_world_b))
