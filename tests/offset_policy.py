"""Test policies shared by the insertion tests: the truth, with one estimate moved by a fixed offset."""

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


class AOffsetPolicy(Policy):
    """Reports B exactly and A moved by ``offset_in_a`` [m] in A's own frame: the grasp lands that far off
    on A, so A sits in the hand by minus that offset from where the plan assumes."""

    name = "a-offset"
    uses_ground_truth = True

    def __init__(self, offset_in_a):
        self.offset_in_a = offset_in_a

    def observe_ground_truth(self, truth):
        self.truth = truth

    def predict(self, cloud_a, cloud_b):
        T_world_a = self.truth.T_world_a @ make_pose(translation=self.offset_in_a)
        return PosePrediction(m_a=invert_pose(T_world_a), m_b=invert_pose(self.truth.T_world_b))
