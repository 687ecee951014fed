"""Whole trials: the oracle assembles, a wrong pose fails with a named reason, same seed -> same trial, the CLI."""

import json

import numpy as np
import pytest

from simassembly.eval.results import success_lower_bound
from simassembly.eval.trial import run_trial
from simassembly.geometry import invert_pose, make_pose
from simassembly.policies import PosePrediction, make_policy
from simassembly.policies.base import Policy
from simassembly.run import main as run_main
from simassembly.tasks import get_task, task_names


@pytest.mark.slow
@pytest.mark.parametrize("name", task_names())
def test_oracle_assembles(name):
    r = run_trial(get_task(name), make_policy("oracle"), seed=1)
    assert r.success, (r.failure, r.detail)
    assert r.pred_err_a_mm < 1e-9 and r.pred_err_b_mm < 1e-9
    assert r.t_err_mm < 10.0 and r.sim_time > 5.0


@pytest.mark.slow
def test_same_seed_same_outcome_and_final_poses():
    task = get_task("cup")
    a = run_trial(task, make_policy("noisy-oracle", options={"pose_noise": "5,3"}), seed=2)
    b = run_trial(task, make_policy("noisy-oracle", options={"pose_noise": "5,3"}), seed=2)
    assert (a.success, a.failure) == (b.success, b.failure)
    assert np.array_equal(np.array(a.final_pose_a), np.array(b.final_pose_a))
    assert np.array_equal(np.array(a.final_pose_b), np.array(b.final_pose_b))
    assert a.pred_err_a_mm == b.pred_err_a_mm


class ShiftedPlacePolicy(Policy):
    """Reports A exactly but B 25 mm off along world y: the robot places A where B is not."""

    name = "shifted"
    uses_ground_truth = True

    def observe_ground_truth(self, truth):
        self.truth = truth

    def predict(self, cloud_a, cloud_b):
        Tb = make_pose(translation=[0.0, 0.025, 0.0]) @ self.truth.T_world_b
        return PosePrediction(m_a=invert_pose(self.truth.T_world_a), m_b=invert_pose(Tb))


@pytest.mark.slow
@pytest.mark.parametrize("name", task_names())
def test_wrong_place_pose_fails_physically(name):
    r = run_trial(get_task(name), ShiftedPlacePolicy(), seed=1)
    assert not r.success and r.failure is not None and r.failure not in ("missed_grasp", "unreachable"), r


class FarAwayPolicy(ShiftedPlacePolicy):
    def predict(self, cloud_a, cloud_b):
        Tb = make_pose(translation=[3.0, 0.0, 0.0]) @ self.truth.T_world_b
        return PosePrediction(m_a=invert_pose(self.truth.T_world_a), m_b=invert_pose(Tb))


@pytest.mark.slow
def test_unreachable_pose_is_a_named_failure():
    r = run_trial(get_task("cup"), FarAwayPolicy(), seed=0)
    assert not r.success and r.failure == "unreachable"


@pytest.mark.slow
def test_noisy_oracle_error_has_the_stated_size_and_is_seeded_per_trial():
    task = get_task("plug")
    r = run_trial(task, make_policy("noisy-oracle", options={"pose_noise": "30,20"}), seed=3)
    # the centre moves by exactly 30 mm; a 20 deg turn stays 20 deg modulo the 180-deg symmetry
    for mm, deg in ((r.pred_err_a_mm, r.pred_err_a_deg), (r.pred_err_b_mm, r.pred_err_b_deg)):
        assert abs(mm - 30.0) < 1e-6 and abs(deg - 20.0) < 1e-6
    # a fresh policy object gives the same noise for the same trial seed
    again = run_trial(task, make_policy("noisy-oracle", options={"pose_noise": "30,20"}), seed=3)
    assert again.final_pose_a == r.final_pose_a


def test_binomial_lower_bound():
    assert success_lower_bound(0, 10) == 0.0
    assert 0.74 < success_lower_bound(10, 10) < 0.75  # 0.05 ** (1/10)
    assert success_lower_bound(5, 10) < 0.5


def test_cli_unknown_task_and_policy_exit_2(capsys):
    assert run_main(["--task", "toast", "--trials", "1"]) == 2
    err = capsys.readouterr().err
    assert "toast" in err and "bread" in err and "plug" in err
    assert run_main(["--task", "cup", "--policy", "magic", "--trials", "1"]) == 2
    err = capsys.readouterr().err
    assert "magic" in err and "oracle" in err and "noisy-oracle" in err
    assert run_main(["--task", "cup", "--trials", "0"]) == 2
    assert run_main(["--task", "cup", "--policy", "noisy-oracle", "--pose-noise", "abc", "--trials", "1"]) == 2
    assert run_main(["--task", "cup", "--split", "val", "--trials", "1"]) == 2


@pytest.mark.slow
def test_cli_table_and_json(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "2", "--seed", "4", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "success" in text and "95% lower bound" in text and "t_err[mm]" in text
    r = json.loads(out.read_text())
    assert r["task"] == "bread" and r["policy"] == "oracle" and r["seed"] == 4
    assert [t["seed"] for t in r["trials"]] == [4, 5]
    assert r["success_rate"] == sum(t["success"] for t in r["trials"]) / 2
    for t in r["trials"]:
        assert {"seed", "success", "failure", "t_err_mm", "r_err_deg"} <= set(t)
