"""Graded outcomes: the furthest stage of a trial, from the executor's phases and the physical check."""

from __future__ import annotations

import json

import pytest

from simassembly.control.trajectory import Phase
from simassembly.errors import ConfigError
from simassembly.eval.results import format_table, trial_from_json
from simassembly.eval.stages import STAGES, Stage, execution_stage, stage_counts, trial_stage
from simassembly.eval.trial import TrialResult, run_trial
from simassembly.geometry import invert_pose, make_pose
from simassembly.policies import PosePrediction, make_policy
from simassembly.policies.base import Policy
from simassembly.tasks import get_task

ALL = list(Phase)  # a whole plan, in order


def upto(phase: Phase) -> list[Phase]:
    """The phases of a plan that completed up to and including ``phase``."""
    return ALL[: ALL.index(phase) + 1]


def test_stage_names_are_ordered_and_unique():
    assert STAGES[0] == "none" and STAGES[-1] == "assembled" and len(set(STAGES)) == len(STAGES)


@pytest.mark.parametrize("done, want", [
    ([], Stage.PLANNED),
    (upto(Phase.APPROACH), Stage.PLANNED),  # missed grasp at CLOSE: CLOSE is not done
    (upto(Phase.CLOSE), Stage.GRASPED),  # missed grasp at LIFT
    (upto(Phase.LIFT), Stage.LIFTED),  # dropped during TRANSIT
    (upto(Phase.TRANSIT), Stage.CARRIED),
    (upto(Phase.DESCEND), Stage.ALIGNED),  # dropped or unstable during INSERT
    (upto(Phase.INSERT), Stage.INSERTED),
    (ALL, Stage.INSERTED),  # every phase done but the trial was not checked (unstable while settling)
])
def test_stage_of_an_unchecked_execution(done, want):
    assert execution_stage(done) is want
    assert trial_stage(done, checked=False) is want


@pytest.mark.parametrize("check_failure, success, want", [
    ("not_released", False, Stage.INSERTED),
    ("not_settled", False, Stage.RELEASED),
    ("lid_not_seated", False, Stage.SETTLED),
    ("pose_out_of_tolerance", False, Stage.SETTLED),
    (None, True, Stage.ASSEMBLED),
])
def test_stage_of_a_checked_trial(check_failure, success, want):
    assert trial_stage(ALL, checked=True, check_failure=check_failure, success=success) is want


def test_stage_counts_lists_every_stage_in_order():
    counts = stage_counts(["assembled", "settled", "assembled"])
    assert list(counts) == list(STAGES) and counts["assembled"] == 2 and counts["settled"] == 1 and counts["none"] == 0


def _trial_json(**kw) -> dict:
    r = TrialResult(task="cup", policy="oracle", seed=0, shape_seed=1, success=False, failure="dropped",
                    detail="", t_err_mm=1.0, r_err_deg=2.0, stage="lifted")
    return json.loads(json.dumps({**r.to_json(), **kw}))


def test_results_file_stage_is_checked_and_old_files_resume():
    assert trial_from_json(_trial_json(), "t").stage == "lifted"
    old = _trial_json()
    del old["stage"]  # a file written before the field existed
    assert trial_from_json(old, "t").stage == "none"
    with pytest.raises(ConfigError, match="stage"):
        trial_from_json(_trial_json(stage="flying"), "t")
    with pytest.raises(ConfigError, match="assembled"):
        trial_from_json(_trial_json(stage="assembled"), "t")
    assert "lifted" in format_table([trial_from_json(_trial_json(), "t")])


class _TruthPolicy(Policy):
    """Reports A exactly and B moved by ``B_SHIFT`` [m] in the world frame."""

    name = "shifted"
    uses_ground_truth = True
    B_SHIFT = (0.0, 0.0, 0.0)

    def observe_ground_truth(self, truth):
        self.truth = truth

    def predict(self, cloud_a, cloud_b):
        Tb = make_pose(translation=list(self.B_SHIFT)) @ self.truth.T_world_b
        return PosePrediction(m_a=invert_pose(self.truth.T_world_a), m_b=invert_pose(Tb))


class _ShiftedPlace(_TruthPolicy):
    B_SHIFT = (0.0, 0.025, 0.0)  # A is put down 25 mm beside B


class _FarAway(_TruthPolicy):
    B_SHIFT = (3.0, 0.0, 0.0)  # out of the arm's reach


@pytest.mark.slow
def test_success_is_assembled():
    r = run_trial(get_task("cup"), make_policy("oracle"), seed=1)
    assert r.success and r.stage == "assembled", r


@pytest.mark.slow
def test_wrong_place_pose_is_released_or_settled_not_assembled():
    r = run_trial(get_task("cup"), _ShiftedPlace(), seed=1)
    assert not r.success and r.stage in ("released", "settled"), (r.failure, r.stage, r.detail)


@pytest.mark.slow
def test_unreachable_has_no_stage():
    r = run_trial(get_task("cup"), _FarAway(), seed=0)
    assert r.failure == "unreachable" and r.stage == "none", r
