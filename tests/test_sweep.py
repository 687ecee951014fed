"""Tolerance curves: flags and their exit codes, the 50% point, the intervals, the files, the noisy oracle's
error modes, and (slow) a tiny sweep whose large error fails where no error succeeds."""

import csv
import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.stats import beta

import simassembly.eval.sweep as sweep_lib
from simassembly.errors import ConfigError
from simassembly.eval import runner
from simassembly.eval.metrics import success_interval
from simassembly.eval.sweep import (
    Condition,
    SweepConfig,
    TrialRecord,
    fifty_percent_point,
    level_row,
    parse_levels,
    placement_error,
    prepare,
    task_rows,
    write_csv,
)
from simassembly.eval.trial import TrialResult
from simassembly.geometry import Symmetry, axis_angle_to_matrix, invert_pose, make_pose, relative_pose_error
from simassembly.policies import make_policy
from simassembly.policies.base import GroundTruth
from simassembly.sweep import main as sweep_main

COMMITTED = Path(__file__).resolve().parents[1] / "results"


@pytest.fixture
def no_trials(monkeypatch):
    """Any trial the sweep starts fails the test: bad input must exit before the first one."""
    def refuse(*args, **kwargs):
        raise AssertionError("a trial was started")

    monkeypatch.setattr(runner, "run_job", refuse)
    monkeypatch.setattr(sweep_lib, "open_pool", refuse)


# ------------------------------------------------------------------------------------------- flags
@pytest.mark.parametrize("args, named", [
    (["--task", "toast", "--pose-noise", "0,5"], ["toast", "bread", "cup", "plug"]),
    (["--task", "cup", "--pose-noise", "0,-2"], ["--pose-noise", "-2", ">= 0"]),
    (["--task", "cup", "--pose-noise", "0,abc"], ["--pose-noise", "abc", "not a number"]),
    (["--task", "cup", "--rotation-noise", "5,nan"], ["--rotation-noise", "nan", "finite"]),
    (["--task", "cup", "--pose-noise", "2,2"], ["--pose-noise", "given twice"]),
    (["--task", "cup"], ["--pose-noise", "--rotation-noise"]),
    (["--pose-noise", "0,5"], ["--task", "cup", "plug"]),
    (["--task", "cup", "--pose-noise", "0", "--policy", "oracle"], ["--policy: only with --sensor-noise"]),
    (["--task", "cup", "--pose-noise", "0", "--workers", "0"], ["--workers", "0"]),
])
def test_bad_flags_exit_2_naming_the_value_before_any_trial(args, named, capsys, tmp_path, no_trials):
    trials = [] if "--trials" in args else ["--trials", "2"]
    assert sweep_main([*args, *trials, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    for word in named:
        assert word in err, (word, err)
    assert not (tmp_path / "out").exists()


def test_trials_below_one_exit_2(capsys, tmp_path, no_trials):
    assert sweep_main(["--task", "cup", "--pose-noise", "0", "--trials", "0", "--out", str(tmp_path)]) == 2
    assert "--trials 0" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # argparse refuses a non-integer with its own exit 2
        sweep_main(["--task", "cup", "--pose-noise", "0", "--trials", "many"])
    assert exc.value.code == 2 and "'many'" in capsys.readouterr().err


def test_out_path_that_is_a_file_exits_2(capsys, tmp_path, no_trials):
    f = tmp_path / "curves"
    f.write_text("not a folder")
    assert sweep_main(["--task", "cup", "--pose-noise", "0", "--trials", "1", "--out", str(f)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and str(f) in err and "not a folder" in err
    assert f.read_text() == "not a folder"


def test_parse_levels_sorts_and_keeps_zero():
    assert parse_levels("10, 0,2.5", "--pose-noise") == (0.0, 2.5, 10.0)
    with pytest.raises(ConfigError, match="inf"):
        parse_levels("inf", "--rotation-noise")


def test_level_zero_is_run_once_and_anchors_both_curves():
    cfg = SweepConfig(tasks=("cup",), translation_mm=(0.0, 5.0), rotation_deg=(2.0, 10.0))
    assert cfg.conditions() == [Condition(0, 0), Condition(0, 2), Condition(0, 10), Condition(5, 0)]
    assert cfg.axis_levels("translation") == (0.0, 5.0) and cfg.axis_levels("rotation") == (0.0, 2.0, 10.0)
    only_rot = SweepConfig(tasks=("cup",), rotation_deg=(2.0,))
    assert only_rot.axis_levels("rotation") == (2.0,) and only_rot.axis_levels("translation") == ()


# ------------------------------------------------------------------------------------------- 50% point
def test_fifty_percent_point_interpolates_between_the_bracketing_levels():
    c = fifty_percent_point([0, 2, 5, 10], [1.0, 0.9, 0.3, 0.0])
    assert c.status == "interpolated" and c.value == pytest.approx(2 + 0.4 / 0.6 * 3)
    assert fifty_percent_point([0, 4, 8], [1.0, 0.5, 0.2]).value == pytest.approx(4.0)  # 0.5 itself is not below
    assert fifty_percent_point([0, 5, 10, 20], [1.0, 0.4, 0.7, 0.0]).value == pytest.approx(25 / 6)  # the first fall


def test_fifty_percent_point_not_reached_or_below_the_lowest_level():
    c = fifty_percent_point([0, 5, 10], [1.0, 0.8, 0.55])
    assert c.value is None and c.text("mm", [0, 5, 10]) == "not reached (> 10 mm)"
    low = fifty_percent_point([2, 5], [0.3, 0.0])
    assert low.value is None and low.status == "below the lowest level" and "< 2 deg" in low.text("deg", [2, 5])
    with pytest.raises(ValueError):
        fifty_percent_point([5, 0], [1.0, 0.0])


# ------------------------------------------------------------------------------------------- intervals
def _record(mm, deg, seed, failure=None):
    return TrialRecord(mm, deg, seed, 10000 + seed, failure is None, failure, "assembled" if failure is None else "released",
                       deg * 0.8, 1.0, 0.5)


@pytest.mark.parametrize("k, n", [(0, 20), (1, 20), (10, 20), (19, 20), (20, 20), (3, 7), (1, 1)])
def test_level_intervals_are_clopper_pearson_beta_quantiles(k, n):
    records = [_record(5, 0, s, None if s < k else "lid_not_seated") for s in range(n)]
    row = level_row("cup", "translation", 5.0, records, range(n))
    assert (row.n, row.successes) == (n, k)
    lo, hi = row.ci
    assert lo == pytest.approx(0.0 if k == 0 else beta.ppf(0.025, k, n - k + 1), abs=1e-9)
    assert hi == pytest.approx(1.0 if k == n else beta.ppf(0.975, k + 1, n - k), abs=1e-9)
    assert lo <= k / n <= hi


def test_level_interval_known_value():
    lo, hi = success_interval(10, 20)  # the textbook exact interval for 10/20
    assert (round(lo, 4), round(hi, 4)) == (0.2720, 0.7280)
    assert success_interval(0, 0) == (0.0, 1.0)


# ------------------------------------------------------------------------------------------- files
def test_csv_rows_counts_intervals_and_failure_columns(tmp_path):
    cfg = SweepConfig(tasks=("cup",), translation_mm=(0.0, 10.0), rotation_deg=(5.0,), trials=4)
    records = [_record(0, 0, s) for s in range(4)]
    records += [_record(10, 0, 0), *(_record(10, 0, s, "lid_not_seated") for s in (1, 2)), _record(10, 0, 3, "dropped")]
    records += [_record(0, 5, s) for s in range(3)]  # rotation 5 deg unfinished: no row yet
    records += [_record(10, 0, 9, "dropped")]  # a seed outside 0..3 is not counted
    rows = task_rows(cfg, "cup", records)
    write_csv(tmp_path / "cup.csv", rows)
    with open(tmp_path / "cup.csv", newline="") as f:
        got = list(csv.DictReader(f))
    assert [(r["axis"], r["level"]) for r in got] == [("translation", "0"), ("translation", "10"), ("rotation", "0")]
    ten = got[1]
    assert (ten["n"], ten["successes"], ten["rate"], ten["unit"], ten["pose_noise"]) == ("4", "1", "0.2500", "mm", "10,0")
    assert (ten["fail_lid_not_seated"], ten["fail_dropped"], got[0]["fail_dropped"]) == ("2", "1", "0")
    lo, hi = success_interval(1, 4)
    assert (float(ten["ci_lo"]), float(ten["ci_hi"])) == (round(lo, 4), round(hi, 4))
    assert got[2]["n"] == "4" and got[2]["successes"] == "4"  # the shared error-free trials anchor the rotation curve
    assert [p.name for p in tmp_path.iterdir()] == ["cup.csv"]  # no temp file left behind


def test_a_task_named_twice_is_run_once():
    from simassembly.sweep import parse_args

    cfg, _ = parse_args(["--task", "cup,plug", "--task", "cup", "--pose-noise", "0", "--trials", "1"])
    assert cfg.tasks == ("cup", "plug")


def _fake_result(job):
    """A trial that fails any pose error of 10 mm or more (cheap, no physics)."""
    mm = float(dict(job.spec.policy_options)["pose_noise"].split(",")[0])
    ok = mm < 10
    return TrialResult(task=job.task.name, policy=job.spec.policy, seed=job.seed, shape_seed=100 + job.seed, success=ok,
                       failure=None if ok else "lid_not_seated", detail="", t_err_mm=mm, r_err_deg=1.0, pred_err_b_deg=0.5,
                       stage="assembled" if ok else "released")


@pytest.fixture
def fake_trials(fake_run_job, monkeypatch):
    monkeypatch.setattr(sweep_lib, "plot_task", lambda *a: None)  # the plot is the slow test's
    return fake_run_job(_fake_result)


def test_fake_sweep_stores_every_trial_and_resumes(tmp_path, fake_trials):
    cfg = SweepConfig(tasks=("cup",), translation_mm=(0.0, 10.0), trials=2, out=tmp_path)
    states = prepare(cfg)
    try:
        assert sweep_lib.run_sweep(cfg, states) == 4
    finally:
        sweep_lib.close(states)
    assert {(j.spec.sensor, dict(j.spec.policy_options)["noise_on"]) for j in fake_trials} == {("ideal", "b")}
    store = json.loads((tmp_path / "cup.json").read_text())
    assert store["schema"] == "simassembly.trials" and store["axes"] == ["mm", "deg"]
    assert store["identity"]["policy"] == "noisy-oracle" and store["identity"]["sensor"] == "ideal"
    assert sorted((t["mm"], t["seed"]) for t in store["trials"]) == [(0, 0), (0, 1), (10, 0), (10, 1)]
    with open(tmp_path / "cup.csv", newline="") as f:
        assert [(r["level"], r["successes"]) for r in csv.DictReader(f)] == [("0", "2"), ("10", "0")]
    fake_trials.clear()
    bigger = SweepConfig(tasks=("cup",), translation_mm=(0.0, 10.0), trials=3, out=tmp_path)
    states = prepare(bigger)
    try:
        assert sweep_lib.run_sweep(bigger, states) == 2  # only seed 2 at each level
    finally:
        sweep_lib.close(states)
    assert sorted((j.seed, dict(j.spec.policy_options)["pose_noise"]) for j in fake_trials) == [(2, "0,0"), (2, "10,0")]


def test_store_drops_policy_errors_and_refuses_another_sweeps_trials(tmp_path, fake_trials):
    cfg = SweepConfig(tasks=("cup",), translation_mm=(0.0,), trials=2, out=tmp_path)
    states = prepare(cfg)
    sweep_lib.run_sweep(cfg, states)
    sweep_lib.close(states)
    path = tmp_path / "cup.json"
    raw = json.loads(path.read_text())
    raw["trials"][1].update(success=False, failure="policy_error", stage="none")
    path.write_text(json.dumps(raw))
    assert [r.seed for r in prepare(cfg, lock=False)["cup"].records] == [0]  # a policy_error is not kept: it runs again
    raw["identity"]["task_file_sha256"] = "0" * 64
    path.write_text(json.dumps(raw))
    with pytest.raises(ConfigError, match="task_file_sha256.*--fresh"):
        prepare(cfg, lock=False)
    assert prepare(cfg, fresh=True, lock=False)["cup"].records == []
    path.write_text("[1, 2]")
    with pytest.raises(ConfigError, match="not a simassembly trial store"):
        prepare(cfg, lock=False)


def test_a_second_sweep_on_the_same_store_is_refused(tmp_path):
    cfg = SweepConfig(tasks=("cup",), translation_mm=(0.0,), trials=1, out=tmp_path)
    states = prepare(cfg)
    try:
        with pytest.raises(ConfigError, match="another run"):
            prepare(cfg)
    finally:
        sweep_lib.close(states)


def test_the_committed_schema_1_stores_migrate_and_rerun_nothing(tmp_path):
    """results/tolerance/*.json were written before the trial store: read through the migration they are today's
    identity, so the documented command runs no trial."""
    import shutil

    from simassembly.sweep import parse_args

    shutil.copytree(COMMITTED / "tolerance", tmp_path / "tolerance")
    cmd = (f"--task cup --task flower --task bread --task plug --pose-noise 0,2,5,7,10,15,20,30,40 --rotation-noise "
           f"2,5,7,10,15,20,30,45 --trials 20 --seed 0 --out {tmp_path / 'tolerance'}")
    cfg, _ = parse_args(cmd.split())
    assert "key" in json.loads((tmp_path / "tolerance" / "cup.json").read_text())  # schema 1
    states = prepare(cfg, lock=False)
    assert {n: len(s.store) for n, s in states.items()} == {t: 17 * 20 for t in cfg.tasks}
    assert sweep_lib.missing_trials(cfg, states) == 0
    assert [r.n for r in task_rows(cfg, "cup", states["cup"].records)] == [20] * 18  # 9 + 9 levels, level 0 on both


def test_a_schema_1_store_of_another_task_file_is_refused(tmp_path):
    raw = json.loads((COMMITTED / "tolerance" / "cup.json").read_text())
    raw["key"]["task_file_sha256"] = "0" * 64
    (tmp_path / "cup.json").write_text(json.dumps(raw))
    with pytest.raises(ConfigError, match="task_file_sha256.*--fresh"):
        prepare(SweepConfig(tasks=("cup",), translation_mm=(0.0,), trials=1, out=tmp_path), lock=False)


# ------------------------------------------------------------------------------------------- the errors
def _truth(rng):
    def pose():
        return make_pose(axis_angle_to_matrix(rng.normal(size=3), rng.uniform(0, 3)), rng.uniform(-0.3, 0.3, 3))

    Ta, Tb = pose(), pose()
    c_a, c_b = np.array([0.01, -0.02, 0.03]), np.array([0.0, 0.01, 0.05])  # centres in the canonical frames [m]
    return GroundTruth(Ta, Tb, Ta[:3, :3] @ c_a + Ta[:3, 3], Tb[:3, :3] @ c_b + Tb[:3, 3]), c_a


def _placed_error(pred, truth, center_a, symmetry=Symmetry()):
    """A's pose relative to B after a rigid pick at A's estimate and a place at B's [mm], [deg]."""
    T_b_a = invert_pose(truth.T_world_b) @ pred.T_world_b @ invert_pose(pred.T_world_a) @ truth.T_world_a
    t, r = relative_pose_error(T_b_a, np.eye(4), symmetry, center_a)
    return 1000 * t, math.degrees(r)


@pytest.mark.parametrize("noise_on", ["a", "b"])
def test_noisy_oracle_on_one_object_puts_exactly_the_error_between_a_and_b(noise_on):
    rng = np.random.default_rng(3)
    policy = make_policy("noisy-oracle", options={"pose_noise": "7,4", "noise_on": noise_on})
    for seed in range(5):
        truth, c_a = _truth(rng)
        policy.reseed(seed)
        policy.observe_ground_truth(truth)
        pred = policy.predict(np.zeros((0, 3)), np.zeros((0, 3)))
        exact = pred.T_world_b if noise_on == "a" else pred.T_world_a
        assert np.allclose(exact, truth.T_world_b if noise_on == "a" else truth.T_world_a)
        t_mm, r_deg = _placed_error(pred, truth, c_a)
        assert t_mm == pytest.approx(7.0, abs=1e-6) and r_deg == pytest.approx(4.0, abs=1e-6)


def test_noisy_oracle_default_still_moves_both_and_rejects_an_unknown_target():
    truth, c_a = _truth(np.random.default_rng(0))
    policy = make_policy("noisy-oracle", options={"pose_noise": "7,0"})
    policy.reseed(1)
    policy.observe_ground_truth(truth)
    pred = policy.predict(np.zeros((0, 3)), np.zeros((0, 3)))
    assert not np.allclose(pred.T_world_a, truth.T_world_a) and not np.allclose(pred.T_world_b, truth.T_world_b)
    assert _placed_error(pred, truth, c_a)[0] != pytest.approx(7.0, abs=1e-3)  # two errors combine
    with pytest.raises(ConfigError, match="noise_on.*'c'.*a, b, both"):
        make_policy("noisy-oracle", options={"noise_on": "c"})


def _pair(center, symmetry=Symmetry()):
    bounds = np.array([center - 0.01, center + 0.01])
    return SimpleNamespace(symmetry_a=symmetry, symmetry_b=symmetry, a=SimpleNamespace(mesh=SimpleNamespace(bounds=bounds)))


def test_placement_error_of_estimates():
    rng = np.random.default_rng(5)
    Mt_a = invert_pose(make_pose(axis_angle_to_matrix(rng.normal(size=3), 1.0), [0.4, 0.1, 0.02]))
    Mt_b = invert_pose(make_pose(axis_angle_to_matrix(rng.normal(size=3), 2.0), [0.5, -0.1, 0.0]))
    pair = _pair(np.array([0.0, 0.0, 0.04]))
    assert placement_error(Mt_a, Mt_b, Mt_a, Mt_b, pair) == pytest.approx((0.0, 0.0), abs=1e-9)
    shift = make_pose(translation=[0.0, 0.006, 0.0])  # B estimated 6 mm off in the world
    t, r = placement_error(Mt_a, invert_pose(shift @ invert_pose(Mt_b)), Mt_a, Mt_b, pair)
    assert (t, r) == pytest.approx((0.006, 0.0), abs=1e-9)
    # one world offset on both estimates cancels when A needs no turn to reach B (the offset in the hand is carried
    # along unturned), and not otherwise: the transit turns it
    Mt_a_same_turn = invert_pose(make_pose(invert_pose(Mt_b)[:3, :3], [0.4, 0.1, 0.02]))
    for M_a, cancels in ((Mt_a_same_turn, True), (Mt_a, False)):
        both = invert_pose(shift @ invert_pose(M_a)), invert_pose(shift @ invert_pose(Mt_b))
        t, r = placement_error(*both, M_a, Mt_b, pair)
        assert (t < 1e-9) == cancels and r == pytest.approx(0.0, abs=1e-7)
    # a turn of A's estimate about A's own symmetry axis is no error
    sym = Symmetry(continuous_axis=np.array([0.0, 0.0, 1.0]))
    T_est = invert_pose(Mt_a) @ make_pose(axis_angle_to_matrix([0, 0, 1], 0.7))
    assert placement_error(invert_pose(T_est), Mt_b, Mt_a, Mt_b, _pair(np.array([0.0, 0.0, 0.04]), sym)) == \
        pytest.approx((0.0, 0.0), abs=1e-7)


# ------------------------------------------------------------------------------------------- end to end
@pytest.mark.slow
def test_tiny_sweep_large_error_fails_where_none_succeeds(tmp_path, monkeypatch, capsys):
    out = tmp_path / "tolerance"
    args = ["--task", "cup", "--pose-noise", "0,80", "--trials", "2", "--out", str(out),
            "--data", str(tmp_path / "data"), "--shapes", "2"]
    assert sweep_main(args) == 0
    with open(out / "cup.csv", newline="") as f:
        rows = {r["level"]: r for r in csv.DictReader(f)}
    assert set(rows) == {"0", "80"} and all(r["axis"] == "translation" and r["n"] == "2" for r in rows.values())
    assert rows["0"]["successes"] == "2" and rows["80"]["successes"] == "0"
    trials = json.loads((out / "cup.json").read_text())["trials"]
    assert sorted((t["mm"], t["seed"]) for t in trials) == [(0, 0), (0, 1), (80, 0), (80, 1)]
    assert all(t["failure"] not in ("unreachable", "internal_error", "policy_error") for t in trials if t["mm"] == 80)
    assert (out / "cup.png").stat().st_size > 10_000
    summary = (out / "summary.md").read_text()
    assert "| cup |" in summary and "not swept" in summary and "mm" in summary
    assert "cup: 50% point translation" in capsys.readouterr().out

    ran = []
    real = runner.run_job

    def counting(job, policies, on_tick=None):
        ran.append(job)
        return real(job, policies, on_tick)

    monkeypatch.setattr(runner, "run_job", counting)
    assert sweep_main([*args[:5], "3", *args[6:]]) == 0  # one more seed: only seed 2 at each level runs
    assert sorted((j.seed, dict(j.spec.policy_options)["pose_noise"]) for j in ran) == [(2, "0,0"), (2, "80,0")]
