"""The success-rate gate: the checked-in baseline is valid, an unmet baseline fails, a broken grasp fails the gate."""

import json
from pathlib import Path

import pytest

from simassembly.control import planner
from simassembly.errors import ConfigError
from simassembly.geometry import make_pose
from simassembly.regress import DEFAULT_BASELINE, load_baseline
from simassembly.regress import main as regress_main
from simassembly.sim.sensor import DEFAULT_SENSOR
from simassembly.tasks import task_names


def _baseline(tmp_path, payload) -> str:
    p = tmp_path / "baseline.json"
    p.write_text(json.dumps(payload))
    return str(p)


def test_checked_in_baseline_gates_the_oracle_on_registered_tasks():
    """The gate watches at least the paper's four robot tasks; a row for a newer task is optional (the
    registry-wide tests cover every task file), but every row must name a registered task."""
    rows = load_baseline(DEFAULT_BASELINE, ["oracle"])
    assert {"cup", "flower", "bread", "plug"} <= {r.task for r in rows} <= set(task_names())
    assert all(r.trials >= 10 and r.tolerance >= 0 for r in rows)


@pytest.mark.parametrize("payload, needle", [
    ({"magic": {}}, "magic"),
    ({"oracle": {"toast": {"seed": 0, "trials": 1, "successes": 1}}}, "toast"),
    ({"oracle": {"cup": {"seed": 0, "trials": 2, "successes": 3}}}, "successes = 3"),
    ({"oracle": {"cup": {"seed": -1, "trials": 2, "successes": 1}}}, "seed = -1"),
    ({"tolerance": "one", "oracle": {}}, "tolerance"),
])
def test_bad_baseline_is_a_config_error(tmp_path, payload, needle):
    with pytest.raises(ConfigError, match=needle):
        load_baseline(Path(_baseline(tmp_path, payload)))


def test_gate_cli_bad_input_exit_2(tmp_path, capsys):
    path = _baseline(tmp_path, {"oracle": {"cup": {"seed": 0, "trials": 1, "successes": 1}}})
    assert regress_main(["--baseline", path, "--tasks", "plug"]) == 2
    assert "plug" in capsys.readouterr().err
    assert regress_main(["--baseline", path, "--policies", "noisy-oracle"]) == 2
    assert regress_main(["--baseline", str(tmp_path / "none.json")]) == 2
    assert regress_main(["--baseline", path, "--workers", "-1"]) == 2


@pytest.mark.slow
def test_gate_passes_then_fails_an_unmet_baseline(tmp_path, capsys):
    ok = _baseline(tmp_path, {"tolerance": 0, "oracle": {"bread": {"seed": 0, "trials": 1, "successes": 1}}})
    assert regress_main(["--baseline", ok, "--workers", "1"]) == 0
    assert "passed" in capsys.readouterr().out
    # 60 mm / 45 deg pose errors cannot assemble; a baseline claiming they do must fail the gate
    unmet = _baseline(tmp_path, {"tolerance": 0, "noisy-oracle": {
        "options": {"pose_noise": "60,45"}, "bread": {"seed": 0, "trials": 1, "successes": 1}}})
    assert regress_main(["--baseline", unmet, "--workers", "1"]) == 1
    out = capsys.readouterr().out
    assert "FAIL" in out and "FAILED" in out and "failed seeds: 0" in out


@pytest.mark.slow
def test_broken_grasp_fails_the_gate(tmp_path, monkeypatch, capsys):
    """A TCP calibrated 3 cm off along the jaws' closing line: the oracle gate must notice (in-process, 1 worker)."""
    real = planner.IKSolver.solve
    offset = make_pose(translation=[0.0, 0.03, 0.0])
    monkeypatch.setattr(planner.IKSolver, "solve", lambda self, T, q: real(self, T @ offset, q))
    path = _baseline(tmp_path, {"tolerance": 1, "oracle": {"cup": {"seed": 0, "trials": 2, "successes": 2}}})
    assert regress_main(["--baseline", path, "--workers", "1"]) == 1
    assert "missed_grasp" in capsys.readouterr().out


def test_the_gate_states_the_drop_it_detects():
    from math import comb

    from simassembly.regress import detectable_drop

    def fail_prob(b, n, t, p):  # exact: P(successes < b - t) at true rate p
        return sum(comb(n, k) * p**k * (1 - p) ** (n - k) for k in range(0, b - t))

    for b, n, t in ((10, 10, 1), (8, 10, 1), (20, 20, 1), (40, 40, 2)):
        d = detectable_drop(b, n, t)
        p = b / n - d
        assert fail_prob(b, n, t, p) >= 0.95 > fail_prob(b, n, t, p + 0.01 * b / n), (b, n, t, d)
    assert detectable_drop(10, 10, 1) > detectable_drop(20, 20, 1) > detectable_drop(40, 40, 2)  # more trials, finer
    assert detectable_drop(0, 10, 0) == 1.0  # nothing below zero successes can fail the gate


def test_a_row_can_name_its_sensor_and_a_bad_one_is_refused(tmp_path):
    rows = load_baseline(Path(_baseline(tmp_path, {
        "oracle": {"cup": {"seed": 0, "trials": 1, "successes": 1}},
        "oracle-realistic": {"policy": "oracle", "sensor": "realistic", "cup": {"seed": 0, "trials": 1, "successes": 1}}})))
    assert [(r.policy, r.spec.policy, r.spec.sensor) for r in rows] == [("oracle", "oracle", DEFAULT_SENSOR),
                                                                        ("oracle-realistic", "oracle", "realistic")]
    with pytest.raises(ConfigError, match="'lidar'.*realistic"):
        load_baseline(Path(_baseline(tmp_path, {"oracle": {"sensor": "lidar", "cup": {"seed": 0, "trials": 1, "successes": 1}}})))


@pytest.mark.slow
def test_a_sensor_row_scans_with_that_sensor(tmp_path, monkeypatch):
    """The row's sensor reaches the trial: the job carries the preset's model, not the ideal one."""
    from simassembly.eval import runner
    from simassembly.sim.sensor import get_sensor

    seen = []
    real = runner.run_job

    def spy(job, policies, on_tick=None):
        seen.append(job.spec.sensor_model())
        return real(job, policies, on_tick)

    monkeypatch.setattr(runner, "run_job", spy)
    path = _baseline(tmp_path, {"tolerance": 0, "r": {"policy": "oracle", "sensor": "harsh",
                                                      "bread": {"seed": 0, "trials": 1, "successes": 1}}})
    assert regress_main(["--baseline", path, "--workers", "1"]) == 0
    assert seen == [get_sensor("harsh")]
