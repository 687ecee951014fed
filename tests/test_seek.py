"""The seek past the estimated seat (control/insertion/seek.py, ``[insertion] seek_depth_mm``): A goes on under force
guard until it touches, never farther than the fingers clear B, and the task file's key is validated."""

from __future__ import annotations

import dataclasses
import functools
import math
import re

import numpy as np
import pytest

from simassembly.control.insertion import InsertionOutcome
from simassembly.control.planner import fingers_free_travel
from simassembly.errors import ConfigError
from simassembly.eval.trial import run_trial
from simassembly.geometry import invert_pose, make_pose
from simassembly.hardware import PAD_HALF_LENGTH
from simassembly.policies.base import Policy, PosePrediction
from simassembly.tasks import get_task
from simassembly.tasks.loader import load_task_file
from simassembly.tasks.refinement import RefinementConfig
from simassembly.tasks.spec import InsertionSpec

DOWN = np.array([0.0, 0.0, -1.0])


def _tcp_down(at=(0.0, 0.0, 0.3)) -> np.ndarray:
    """A TCP whose approach (z) points straight down."""
    R = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    return make_pose(R, at)


def test_free_travel_is_the_gap_below_the_fingertips():
    T = _tcp_down()
    margin = 0.01
    below = np.array([[0.0, 0.0, 0.3 - PAD_HALF_LENGTH - margin - 0.025]])  # 25 mm under the fingers' box
    assert fingers_free_travel(T, 0.02, DOWN, below, margin) == pytest.approx(0.025)


def test_free_travel_ignores_what_lies_beside_or_behind_the_fingers():
    T = _tcp_down()
    beside = np.array([[0.2, 0.0, 0.1], [0.0, 0.2, 0.1]])  # far to the side: never in the way going down
    above = np.array([[0.0, 0.0, 0.6]])  # behind: moving away from it
    assert math.isinf(fingers_free_travel(T, 0.02, DOWN, beside, 0.01))
    assert math.isinf(fingers_free_travel(T, 0.02, DOWN, above, 0.01))
    assert math.isinf(fingers_free_travel(T, 0.02, DOWN, np.zeros((0, 3)), 0.01))


def test_free_travel_is_zero_for_a_point_already_between_the_fingers():
    T = _tcp_down()
    assert fingers_free_travel(T, 0.02, DOWN, np.array([[0.0, 0.0, 0.3]]), 0.01) == 0.0


def test_free_travel_sees_a_rim_between_wide_open_pads():
    """A ring's rim right under the pads' faces is met; one wider than the fingers is not."""
    T = _tcp_down()
    angles = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    rim = lambda r, z: np.stack([r * np.cos(angles), r * np.sin(angles), np.full_like(angles, z)], axis=1)  # noqa: E731
    z_tip = 0.3 - PAD_HALF_LENGTH - 0.005
    assert fingers_free_travel(T, 0.04, DOWN, rim(0.02, z_tip - 0.01), 0.005) == pytest.approx(0.01, abs=1e-9)
    assert math.isinf(fingers_free_travel(T, 0.04, DOWN, rim(0.06, z_tip - 0.01), 0.005))


@pytest.mark.parametrize("bad", [-0.001, 0.06, math.nan])
def test_seek_depth_out_of_range_is_refused(bad):
    with pytest.raises(ConfigError, match="seek_depth"):
        InsertionSpec(seek_depth=bad)


def test_a_seek_alone_makes_the_insertion_guarded():
    assert not InsertionSpec().guarded
    assert InsertionSpec(seek_depth=0.02).guarded and InsertionSpec(search_radius=0.005).guarded


def test_the_task_file_key_is_read_and_checked(tmp_path):
    flower = get_task("flower")
    assert flower.insertion.seek_depth == pytest.approx(0.030) and flower.insertion.search_radius == 0.0
    assert get_task("bread").insertion.seek_depth == 0.0
    src = flower.path.read_text()
    bad = tmp_path / "flower.toml"
    bad.write_text(re.sub(r"seek_depth_mm = [0-9.]+", "seek_depth_mm = 80.0", src))
    with pytest.raises(ConfigError, match="seek_depth_mm = 80.0"):
        load_task_file(bad, probe=False)


# ----------------------------------------------------------------------------- slow: robot trials
class _ALowered(Policy):
    """The truth, with A's estimate moved ``dz`` [m] along its own canonical z (a flower's stem axis)."""

    name = "a-lowered"
    uses_ground_truth = True

    def __init__(self, dz: float):
        self.dz = dz

    def observe_ground_truth(self, truth):
        self.truth = truth

    def predict(self, cloud_a, cloud_b):
        T_world_a = self.truth.T_world_a @ make_pose(translation=[0.0, 0.0, self.dz])
        return PosePrediction(m_a=invert_pose(T_world_a), m_b=invert_pose(self.truth.T_world_b))


@pytest.mark.slow
def test_the_seek_measures_how_far_the_seat_was_misjudged():
    """A believed 20 mm lower along the stem is placed 20 mm high: the seek goes on until the foot touches the
    vase's floor, about 20 mm (plus the foot's 0-3 mm gap and the guard's lag) past the planned seat."""
    task = get_task("flower")
    # the mechanism alone, on the estimates as given: with the placement prior (on by default) the planner picks
    # another of the flower's symmetric grasps on this seed, one whose fingers leave no room to seek
    raw = RefinementConfig(placement_prior=False)
    trial = functools.partial(run_trial, refinement_config=raw)

    def seek_travel_mm(r) -> float:
        straight, seek = InsertionOutcome.from_json(r.insertion).steps
        assert straight.strategy == "straight" and not straight.guarded and seek.strategy == "seek", r.insertion
        assert seek.went_in and seek.gave_up is None, r.insertion  # it touched
        return 1000.0 * seek.travel

    r = trial(task, _ALowered(-0.020), seed=1)
    assert r.success, r.detail
    went = seek_travel_mm(r)
    assert 18.0 <= went <= 28.0, r.detail
    assert f"touched {went:.1f} mm past the seat" in r.detail  # the prose is rendered from the typed outcome
    exact = trial(task, _ALowered(0.0), seed=1)
    assert exact.success, exact.detail
    went_exact = seek_travel_mm(exact)
    assert went_exact < 8.0 and went - went_exact == pytest.approx(20.0, abs=3.0)
    plain = trial(dataclasses.replace(task, insertion=InsertionSpec()), _ALowered(-0.020), seed=1)
    assert plain.insertion is None and "touched" not in plain.detail  # without the key the place is the stiff line alone
