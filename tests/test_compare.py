"""python -m simassembly.compare: tables, chart, cache reuse and recompute, the sensor named, resume after an interrupt,
policy errors, bad input. The trials are faked through the pool's run_job (one process) unless marked slow."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from simassembly import compare
from simassembly.eval import compare as compare_lib
from simassembly.eval import runner
from simassembly.eval.compare_tables import observations
from simassembly.sim.sensor import get_sensor


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def _fake_result(job):
    from simassembly.eval.trial import TrialResult

    return TrialResult(job.task.name, job.spec.policy, job.seed, 0, False, "dropped", "fake", 1.0, 1.0, stage="released")


@pytest.fixture
def fake_trials(fake_run_job, monkeypatch):
    """Every trial through the pool's run_job (one process: --workers 1) is a cheap fake; returns the jobs run."""
    return fake_run_job(_fake_result)


FAST = ["--task", "cup", "--policies", "oracle", "--no-pose", "--workers", "1"]


@pytest.mark.slow
def test_writes_robot_table_chart_and_reuses_results(tmp_path, monkeypatch):
    out = tmp_path / "cmp"
    args = [*FAST, "--trials", "2", "--out", str(out)]
    assert compare.main(args) == 0
    rows = _rows(out / "robot.csv")
    assert [r["policy"] for r in rows] == ["oracle"] and rows[0]["cup"] == "2" and rows[0]["trials"] == "2"
    assert (out / "success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (out / "results.md").read_text()
    assert "Command: `python -m simassembly.compare --task cup" in text and "Commit: `" in text
    assert "| oracle | 2/2 |" in (out / "robot.md").read_text()

    # a second run reuses every trial: running any job now is an error
    monkeypatch.setattr(runner, "run_job", lambda *a, **k: pytest.fail("recomputed a cached trial"))
    assert compare.main(args) == 0


def test_fresh_robot_recomputes_and_recompute_is_its_old_spelling(tmp_path, fake_trials, capsys):
    args = [*FAST, "--trials", "2", "--out", str(tmp_path / "cmp")]
    assert compare.main(args) == 0 and len(fake_trials) == 2
    assert compare.main(args) == 0 and len(fake_trials) == 2  # cached
    assert compare.main([*args, "--fresh", "robot"]) == 0 and len(fake_trials) == 4
    assert compare.main([*args, "--recompute", "robot"]) == 0 and len(fake_trials) == 6
    assert "--recompute is an old spelling of --fresh" in capsys.readouterr().err
    assert compare.main([*args, "--fresh"]) == 0 and len(fake_trials) == 8  # bare: all


def test_outputs_name_their_sensor_and_the_sensor_keys_the_cache(tmp_path, fake_trials):
    out = tmp_path / "cmp"
    args = [*FAST, "--trials", "1", "--out", str(out)]
    assert compare.main(args) == 0
    assert {j.spec.sensor for j in fake_trials} == {"realistic"}  # the shared default, not the ideal render
    assert "Depth cameras: `realistic`" in (out / "robot.md").read_text()
    assert "depth cameras `realistic`" in (out / "results.md").read_text()
    assert _rows(out / "robot.csv")[0]["sensor"] == "realistic"
    assert compare.main([*args, "--sensor", "harsh", "--sensor-noise-scale", "0.5"]) == 0
    assert len(fake_trials) == 2 and fake_trials[-1].spec.sensor_model() == get_sensor("harsh", 0.5)  # another sensor: run
    assert "Depth cameras: `harsh x 0.5`" in (out / "robot.md").read_text()
    assert _rows(out / "robot.csv")[0]["sensor"] == "harsh x 0.5"


def test_a_cache_of_another_identity_or_the_earlier_layout_is_recomputed(tmp_path, fake_trials):
    out = tmp_path / "cmp"
    args = [*FAST, "--trials", "2", "--out", str(out)]
    assert compare.main(args) == 0
    path = out / "cache" / "robot" / "oracle__cup.json"
    store = json.loads(path.read_text())
    assert store["schema"] == "simassembly.trials" and store["identity"]["policy_fingerprint"] == "builtin:oracle"
    store["identity"]["task_file_sha256"] = "0" * 64  # another task file: a stale cache, not an error
    path.write_text(json.dumps(store))
    assert compare.main(args) == 0 and len(fake_trials) == 4
    path.write_text(json.dumps({"key": {"policy": "oracle"}, "trials": store["trials"]}))  # the layout before the store
    assert compare.main(args) == 0 and len(fake_trials) == 6
    assert json.loads(path.read_text())["schema_version"] == 2


def test_interrupted_run_keeps_finished_trials_and_resumes(tmp_path, monkeypatch):
    out = tmp_path / "cmp"
    args = [*FAST, "--trials", "3", "--out", str(out)]
    calls = []

    def one_then_interrupt(job, policies, on_tick=None):
        calls.append(job.seed)
        if len(calls) > 1:
            raise KeyboardInterrupt
        return _fake_result(job)

    monkeypatch.setattr(runner, "run_job", one_then_interrupt)
    assert compare.main(args) == 130
    cached = json.loads((out / "cache" / "robot" / "oracle__cup.json").read_text())
    assert [t["seed"] for t in cached["trials"]] == [0]
    seen = []
    monkeypatch.setattr(runner, "run_job", lambda job, policies, on_tick=None: seen.append(job.seed) or _fake_result(job))
    assert compare.main(args) == 0
    assert seen == [1, 2]  # only the missing seeds
    assert _rows(out / "robot.csv")[0]["failures"] == "cup: dropped x3"


def test_a_policy_error_stops_the_run_and_is_never_cached(tmp_path, monkeypatch, capsys):
    from simassembly.eval.trial import failed_result
    from simassembly.tasks import get_task as task

    def fail_seed_1(job, policies, on_tick=None):
        if job.seed == 1:
            return failed_result(task("cup"), "oracle", 1, "test", "policy_error", "server went away")
        return _fake_result(job)

    monkeypatch.setattr(runner, "run_job", fail_seed_1)
    out = tmp_path / "cmp"
    assert compare.main([*FAST, "--trials", "3", "--out", str(out)]) == 1
    assert "a policy failed" in capsys.readouterr().err and not (out / "robot.md").exists()
    cached = json.loads((out / "cache" / "robot" / "oracle__cup.json").read_text())
    assert [t["seed"] for t in cached["trials"]] == [0]


@pytest.mark.parametrize("args, words", [
    (["--policies", "nope"], ["'nope'", "se3assembly", "oracle"]),
    (["--task", "teapot"], ["teapot", "bread"]),
    (["--fresh", "everything"], ["everything", "robot, pose, all"]),
    (["--sensor", "lidar"], ["lidar", "realistic"]),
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
    assert compare.main(["--task", "cup", "--policies", "se3assembly", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "se3assembly" in err and "train_baselines --policies se3assembly" in err
    assert [e.label for e in compare_lib.available_policies(["cup"])] == ["oracle"]


@pytest.mark.slow
def test_pose_table_for_a_learned_policy(tmp_path, monkeypatch, fake_trials):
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
    assert [e.label for e in compare_lib.available_policies(["cup"])] == ["oracle", "twobytwo"]
    out = tmp_path / "cmp"
    args = ["--task", "cup", "--trials", "1", "--shapes", "2", "--data", str(data), "--out", str(out), "--workers", "1",
            "--sensor", "ideal"]
    assert compare.main(args) == 0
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
    assert {r["sensor"] for r in rows} == {"ideal"} and "sensor `ideal`" in (out / "pose.md").read_text()
    cached = json.loads((out / "cache" / "pose" / "twobytwo__cup.json").read_text())
    assert cached["identity"]["shapes"] == 2 and cached["identity"]["sensor"] == "ideal"
    monkeypatch.setattr("simassembly.eval.pose_benchmark.measure", lambda *a, **k: pytest.fail("recomputed a cached benchmark"))
    assert compare.main(args) == 0  # the pose benchmark reused


def test_observations_say_where_a_comparison_policy_wins():
    rows = [{"policy": "twobytwo-matched", "cup": 1, "plug": 6}, {"policy": "se3assembly", "cup": 3, "plug": 3},
            {"policy": "oracle", "cup": 10, "plug": 10}]
    pose = [{"policy": p, "task": "cup", "clouds": "cam", "object": "mean", "rmse_t": t, "rmse_r_deg": r}
            for p, t, r in (("twobytwo-matched", 0.012, 2.5), ("se3assembly", 0.010, 2.0))]
    obs = observations(rows, pose, ["cup", "plug"])
    assert "cup: most robot successes 3 by se3assembly." in obs  # the oracle is not a learned policy
    assert any("`se3assembly` beats `twobytwo-matched` in robot successes on cup (3 vs 1)" in o for o in obs)
    assert not any("on plug" in o and "beats" in o for o in obs)
    assert any("lower camera-cloud RMSE(T) and RMSE(R)" in o and "cup" in o for o in obs)
