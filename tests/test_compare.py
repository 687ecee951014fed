"""python -m simassembly.compare: tables, chart, cache reuse, resume after an interrupt, bad input."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from simassembly import compare

pytestmark = pytest.mark.slow


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_writes_robot_table_chart_and_reuses_results(tmp_path, monkeypatch, capsys):
    out = tmp_path / "cmp"
    args = ["--tasks", "cup", "--trials", "2", "--policies", "oracle", "--no-pose", "--out", str(out), "--workers", "1"]
    assert compare.main(args) == 0
    rows = _rows(out / "robot.csv")
    assert [r["policy"] for r in rows] == ["oracle"] and rows[0]["cup"] == "2" and rows[0]["trials"] == "2"
    assert (out / "success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (out / "results.md").read_text()
    assert "Command: `python -m simassembly.compare --tasks cup" in text and "Commit: `" in text
    assert "| oracle | 2/2 |" in (out / "robot.md").read_text()

    # a second run reuses every trial: running any job now is an error
    def no_jobs(jobs, workers, on_result, pool=None):
        raise AssertionError(f"recomputed {len(jobs)} trials")

    monkeypatch.setattr(compare, "execute_jobs", no_jobs)
    assert compare.main(args) == 0
    # ... unless asked
    calls = []
    monkeypatch.setattr(compare, "execute_jobs", lambda jobs, w, on_result, pool=None: calls.append(len(jobs)) or
                        [on_result(j, r) for j, r in zip(jobs, _fake_results(jobs), strict=True)])
    assert compare.main([*args, "--recompute", "robot"]) == 0
    assert calls == [2]


def _fake_results(jobs):
    from simassembly.eval.trial import TrialResult

    return [TrialResult(j.task.name, j.policy, j.seed, 0, False, "dropped", "fake", 1.0, 1.0) for j in jobs]


def test_interrupted_run_keeps_finished_trials_and_resumes(tmp_path, monkeypatch):
    out = tmp_path / "cmp"
    args = ["--tasks", "cup", "--trials", "3", "--policies", "oracle", "--no-pose", "--out", str(out)]

    def one_then_interrupt(jobs, workers, on_result, pool=None):
        on_result(jobs[0], _fake_results(jobs[:1])[0])
        raise KeyboardInterrupt

    monkeypatch.setattr(compare, "execute_jobs", one_then_interrupt)
    assert compare.main(args) == 130
    cached = json.loads((out / "cache" / "robot" / "oracle__cup.json").read_text())
    assert [t["seed"] for t in cached["trials"]] == [0]
    seen = []
    monkeypatch.setattr(compare, "execute_jobs", lambda jobs, w, on_result, pool=None: seen.extend(j.seed for j in jobs) or
                        [on_result(j, r) for j, r in zip(jobs, _fake_results(jobs), strict=True)])
    assert compare.main(args) == 0
    assert seen == [1, 2]  # only the missing seeds
    assert _rows(out / "robot.csv")[0]["failures"] == "cup: dropped x3"


@pytest.mark.parametrize("args, words", [
    (["--policies", "nope"], ["'nope'", "se3assembly", "oracle"]),
    (["--tasks", "teapot"], ["teapot", "bread"]),
    (["--recompute", "everything"], ["everything", "robot, pose, all"]),
    (["--trials", "0"], ["--trials 0"]),
    (["--workers", "0"], ["--workers 0"]),
])
def test_bad_input_names_the_value_and_the_choices(tmp_path, capsys, args, words):
    assert compare.main([*args, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert not (tmp_path / "x").exists()


def test_missing_checkpoint_says_how_to_train_it(tmp_path, monkeypatch, capsys):
    from simassembly.policies import learned as twobytwo

    monkeypatch.setattr(twobytwo, "POLICY_ROOT", tmp_path / "policies")
    assert compare.main(["--tasks", "cup", "--policies", "se3assembly", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "se3assembly" in err and "train_baselines --policies se3assembly" in err
    assert [e.label for e in compare.available_policies(["cup"])] == ["oracle"]


def test_pose_table_for_a_learned_policy(tmp_path, monkeypatch):
    """A tiny two-step checkpoint in a temporary policies/ folder: pose rows per object and the mean."""
    from simassembly.eval.datasets import build_dataset, dataset_path, load_training_data
    from simassembly.learning.training import TrainConfig, train
    from simassembly.learning.twostep import TwoStepConfig
    from simassembly.policies import learned as twobytwo
    from simassembly.tasks import get_task

    data = tmp_path / "data"
    data.mkdir()
    np.savez(dataset_path(data, "cup", "train"), **build_dataset(get_task("cup"), "train", 3, n_points=128, progress=False))
    np.savez(dataset_path(data, "cup", "test"), **build_dataset(get_task("cup"), "test", 2, n_points=128, progress=False))
    root = tmp_path / "policies"
    train(TrainConfig(tasks=("cup",), name="cup", steps=2, batch=2, threads=1, model=TwoStepConfig.tiny()),
          load_training_data(("cup",), data), root / "twobytwo")
    monkeypatch.setattr(twobytwo, "POLICY_ROOT", root)
    assert [e.label for e in compare.available_policies(["cup"])] == ["oracle", "twobytwo"]
    out = tmp_path / "cmp"
    monkeypatch.setattr(compare, "execute_jobs", lambda jobs, w, on_result, pool=None:
                        [on_result(j, r) for j, r in zip(jobs, _fake_results(jobs), strict=True)])
    assert compare.main(["--tasks", "cup", "--trials", "1", "--shapes", "2", "--data", str(data), "--out", str(out)]) == 0
    rows = _rows(out / "pose.csv")
    assert {(r["policy"], r["clouds"], r["object"]) for r in rows} == {
        ("twobytwo", c, o) for c in ("cam", "full") for o in ("a", "b", "mean")}
    r = next(r for r in rows if r["clouds"] == "cam" and r["object"] == "mean")
    a = next(x for x in rows if x["clouds"] == "cam" and x["object"] == "a")
    b = next(x for x in rows if x["clouds"] == "cam" and x["object"] == "b")
    assert float(r["rmse_t"]) == pytest.approx((float(a["rmse_t"]) + float(b["rmse_t"])) / 2)
    assert float(r["rmse_r_deg"]) > 0  # an untrained network is wrong, and the table says so
    assert "| twobytwo |" in (out / "pose.md").read_text()
    assert "2 steps" in (out / "results.md").read_text()


def test_observations_say_where_a_comparison_policy_wins():
    rows = [{"policy": "twobytwo-matched", "cup": 1, "plug": 6}, {"policy": "se3assembly", "cup": 3, "plug": 3},
            {"policy": "oracle", "cup": 10, "plug": 10}]
    pose = [{"policy": p, "task": "cup", "clouds": "cam", "object": "mean", "rmse_t": t, "rmse_r_deg": r}
            for p, t, r in (("twobytwo-matched", 0.012, 2.5), ("se3assembly", 0.010, 2.0))]
    obs = compare.observations(rows, pose, ["cup", "plug"])
    assert "cup: most robot successes 3 by se3assembly." in obs  # the oracle is not a learned policy
    assert any("`se3assembly` beats `twobytwo-matched` in robot successes on cup (3 vs 1)" in o for o in obs)
    assert not any("on plug" in o and "beats" in o for o in obs)
    assert any("lower camera-cloud RMSE(T) and RMSE(R)" in o and "cup" in o for o in obs)
