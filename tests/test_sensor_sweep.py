"""Sensor-noise curves: flags and their exit codes, the store's key (policy fingerprint, sensor preset), the
aggregation and the files from a fake trial function, and (slow) a tiny learned sweep and its resume."""

import csv
import json
import math

import pytest

import simassembly.eval.sensor_sweep as sensor_lib
from simassembly.errors import ConfigError
from simassembly.eval import runner
from simassembly.eval.metrics import success_interval
from simassembly.eval.sensor_sweep import (
    SensorSweepConfig,
    SensorTrialRecord,
    half_success_scale,
    prepare,
    scale_row,
    task_rows,
)
from simassembly.eval.sweep import close
from simassembly.eval.trial import TrialResult
from simassembly.sim.sensor import get_sensor, noisy_sensor_names
from simassembly.sweep import main as sweep_main
from simassembly.sweep import parse_args
from simassembly.tasks import get_task


@pytest.fixture
def no_trials(monkeypatch):
    """Any trial the sweep starts fails the test: bad input must exit before the first one."""
    def refuse(*args, **kwargs):
        raise AssertionError("a trial was started")

    monkeypatch.setattr(runner, "run_job", refuse)
    monkeypatch.setattr(sensor_lib, "open_pool", refuse)


# ------------------------------------------------------------------------------------------- flags
@pytest.mark.parametrize("args, named", [
    (["--sensor", "lidar"], ["lidar", *noisy_sensor_names()]),  # the presets with noise to scale
    (["--sensor", "ideal"], ["--sensor ideal", "no noise", *noisy_sensor_names()]),
    (["--sensor-noise", "0,-1"], ["--sensor-noise", "-1", ">= 0"]),
    (["--sensor-noise", "0,x"], ["--sensor-noise", "'x'", "not a number"]),
    (["--sensor-noise", "1,1"], ["--sensor-noise", "given twice"]),
    (["--policy", "twobytoo"], ["twobytoo", "twobytwo", "oracle", "remote://"]),
    (["--policy", "noisy-oracle"], ["noisy-oracle", "--pose-noise", "twobytwo", "oracle"]),
    (["--pose-noise", "0,5"], ["--sensor-noise with --pose-noise"]),
    (["--rotation-noise", "5"], ["--sensor-noise with --rotation-noise"]),
    (["--shapes", "5"], ["--sensor-noise with --shapes"]),
    (["--policy", "oracle", "--checkpoint-dir", "."], ["--checkpoint-dir", "only for a learned policy", "twobytwo"]),
    (["--checkpoint-dir", "no/such/folder"], ["--checkpoint-dir no/such/folder", "not a folder"]),
    (["--task", "toast"], ["toast", "cup", "plug"]),
    (["--policy-opt", "threads"], ["--policy-opt", "'threads'", "KEY=VALUE"]),
    (["--outline-refinement", "maybe"], ["--outline-refinement", "'maybe'", "on, off"]),
])
def test_bad_flags_exit_2_naming_the_value_before_any_trial(args, named, capsys, tmp_path, no_trials):
    opts = {"--task": "cup", "--sensor-noise": "0,1", "--trials": "2", "--out": str(tmp_path / "out")}
    extra = []
    for flag, value in zip(args[::2], args[1::2], strict=True):  # a flag of args replaces the default one
        if flag in opts:
            opts[flag] = value
        else:
            extra += [flag, value]
    try:
        assert sweep_main([*(x for kv in opts.items() for x in kv), *extra]) == 2
    except SystemExit as exc:  # argparse refuses a value its flag's type rejects with its own exit 2
        assert exc.code == 2
    err = capsys.readouterr().err
    for word in named:
        assert word in err, (word, err)
    if "twobytoo" in args:
        assert "noisy-oracle" not in err  # refused, so not offered
    assert not (tmp_path / "out").exists()


def test_sensor_flags_need_sensor_noise(capsys, tmp_path, no_trials):
    for flag, value in (("--sensor", "harsh"), ("--policy", "oracle"), ("--checkpoint-dir", str(tmp_path)),
                        ("--policy-opt", "a=b"), ("--outline-refinement", "off")):
        assert sweep_main(["--task", "cup", "--pose-noise", "0", flag, value, "--trials", "1", "--out", str(tmp_path / "o")]) == 2
        assert f"{flag}: only with --sensor-noise" in capsys.readouterr().err


def test_a_missing_checkpoint_in_checkpoint_dir_exits_2_naming_it(capsys, tmp_path, no_trials):
    assert sweep_main(["--task", "cup", "--sensor-noise", "0", "--checkpoint-dir", str(tmp_path), "--trials", "1",
                       "--out", str(tmp_path / "out")]) == 2
    assert str(tmp_path / "cup.pt") in capsys.readouterr().err


def test_parse_defaults_and_checkpoint_dir_per_task(tmp_path):
    cfg, fresh = parse_args(["--task", "cup", "--task", "plug", "--sensor-noise", "2,0,0.5", "--trials", "3",
                             "--checkpoint-dir", str(tmp_path)])
    assert isinstance(cfg, SensorSweepConfig) and not fresh
    assert (cfg.levels, cfg.sensor, cfg.policy, str(cfg.out)) == ((0.0, 0.5, 2.0), "realistic", "twobytwo", "results/sensor_noise")
    assert dict(cfg.options_for("plug")) == {"checkpoint": str(tmp_path / "plug.pt")}
    assert "--checkpoint-dir" in cfg.command() and "--sensor-noise 0,0.5,2" in cfg.command()
    with pytest.raises(ConfigError, match="give one"):
        SensorSweepConfig(tasks=("cup",), scales=(1.0,), checkpoint_dir=tmp_path, policy_options=(("checkpoint", "x.pt"),))


# ------------------------------------------------------------------------------------------- the store's key
def _cfg(tmp_path, **kw):
    return SensorSweepConfig(**{"tasks": ("cup",), "scales": (0.0, 1.0), "trials": 2, "out": tmp_path, **kw})


def _record(k, seed, failure=None, est=1.0):
    return SensorTrialRecord(k, seed, 100 + seed, failure is None, failure, "assembled" if failure is None else "released",
                             2.0, 1.0, est, 0.5, 2 * est, 1.0)


def _identity(cfg, task="cup", model="a" * 64):
    from simassembly.eval.spec import run_identity

    t = get_task(task)
    return run_identity(sensor_lib.base_spec(cfg, t), t, model, vary=sensor_lib.STORE_AXES_SPEC)


def test_store_is_keyed_by_the_policy_fingerprint_and_the_sensor(tmp_path):
    cfg = _cfg(tmp_path)
    key = _identity(cfg)
    assert key["policy_fingerprint"] == "a" * 64 and key["sensor"] == "realistic" and "sensor_noise_scale" not in key
    assert _identity(cfg, model="b" * 64) != key  # another checkpoint
    assert _identity(_cfg(tmp_path, sensor="harsh"))["sensor"] == "harsh"
    assert key["sensor_sha256"] != _identity(_cfg(tmp_path, sensor="kinect_v1"))["sensor_sha256"]
    # the checkpoint's path does not key the store (its bytes do, through the fingerprint): a copy elsewhere is the same model
    assert _identity(_cfg(tmp_path, checkpoint_dir=tmp_path)) == key
    assert _identity(_cfg(tmp_path, policy_options=(("threads", "2"),))) != key


def test_a_store_of_another_sensor_or_a_tolerance_store_is_refused(tmp_path, fake_trials):
    from simassembly.eval import sweep as tolerance

    cfg = _cfg(tmp_path, policy="oracle")
    states = prepare(cfg)
    sensor_lib.run_sensor_sweep(cfg, states)
    close(states)
    with pytest.raises(ConfigError, match="sensor: 'realistic' in the file, 'harsh' now.*--fresh"):
        prepare(_cfg(tmp_path, policy="oracle", sensor="harsh"), lock=False)
    tol = tolerance.SweepConfig(tasks=("cup",), translation_mm=(0.0,), trials=1, out=tmp_path / "tol")
    states = tolerance.prepare(tol)
    tolerance.run_sweep(tol, states)
    close(states)
    with pytest.raises(ConfigError, match="another run.*policy: 'noisy-oracle' in the file"):
        prepare(_cfg(tmp_path / "tol"), lock=False)


def test_prepare_keys_by_the_built_policy(tmp_path):
    s = prepare(_cfg(tmp_path, policy="oracle"), lock=False)["cup"]
    assert s.uses_ground_truth and s.identity["policy_fingerprint"] is None and s.identity["policy"] == "oracle"
    assert s.identity["task_file_sha256"] == get_task("cup").sha256 and s.records == []


def test_the_committed_schema_1_stores_of_today_migrate_and_the_older_ones_are_refused(tmp_path):
    """results/sensor_noise/current holds today's pipeline: read through the migration it runs no trial; the older
    folders (another perception version, checkpoint or preset) are refused, naming what differs."""
    import shutil
    from pathlib import Path

    committed = Path(__file__).resolve().parents[1] / "results" / "sensor_noise"
    for name in ("current", "refined"):
        shutil.copytree(committed / name, tmp_path / name)
    args = ["--task", "cup,flower,bread,plug", "--sensor-noise", "0,0.5,1,2", "--sensor", "realistic", "--policy", "twobytwo",
            "--trials", "10"]
    cfg, _ = parse_args([*args, "--out", str(tmp_path / "current")])
    states = prepare(cfg, lock=False)
    assert {n: len(s.store) for n, s in states.items()} == {t: 40 for t in cfg.tasks}
    assert sensor_lib.missing_trials(cfg, states) == 0
    assert states["plug"].identity["outline_refinement"] is True
    old, _ = parse_args([*args, "--out", str(tmp_path / "refined")])
    with pytest.raises(ConfigError, match="'perception': 'v2'"):
        prepare(old, lock=False)


def test_record_json_round_trip_and_malformed_records(tmp_path):
    r = SensorTrialRecord(0.5, 3, 7, False, "policy_error", "none", math.nan, math.nan, math.nan, math.nan, math.nan, math.nan)
    d = json.loads(json.dumps(r.to_json()))
    back = SensorTrialRecord.from_json(d, "x")
    assert back.scale == 0.5 and back.failure == "policy_error" and math.isnan(back.pred_err_a_mm)
    with pytest.raises(ConfigError, match="malformed"):
        SensorTrialRecord.from_json({**d, "scale": -1}, "x")
    with pytest.raises(ConfigError, match="malformed"):
        SensorTrialRecord.from_json({**d, "success": True}, "x")  # success with a failure named
    with pytest.raises(ConfigError, match="exactly"):
        SensorTrialRecord.from_json({**d, "extra": 1}, "x")


# ------------------------------------------------------------------------------------------- aggregation
@pytest.mark.parametrize("k, n", [(0, 10), (3, 10), (10, 10), (1, 2)])
def test_rows_count_successes_with_clopper_pearson_intervals(k, n):
    records = [_record(1.0, s, None if s < k else "dropped") for s in range(n)] + [_record(1.0, n + 5, "dropped")]
    row = scale_row("cup", 1.0, records, range(n))  # the seed outside 0..n-1 is not counted
    assert (row.n, row.successes, row.failures) == (n, k, {"dropped": n - k} if k < n else {})
    assert row.ci == success_interval(k, n)


def test_half_success_scale_texts():
    rows = [scale_row("cup", kk, [_record(kk, s, None if s < good else "dropped") for s in range(10)], range(10))
            for kk, good in ((0.0, 9), (1.0, 7), (2.0, 1))]
    assert half_success_scale(rows) == f"K = {1 + 0.2 / 0.6:.2f}"
    assert half_success_scale(rows[:2]) == "not reached (> K = 1)"
    assert half_success_scale(rows[2:]) == "below 50% at K = 2"


def _fake_result(job):
    """A trial whose outcome depends on the sensor it was handed: any noise fails odd seeds (cheap, no physics)."""
    sensor = job.spec.sensor_model()
    ok = sensor.is_ideal or job.seed % 2 == 0
    est = 0.0 if sensor.is_ideal else 1000 * sensor.extrinsic_translation_m  # [mm]
    return TrialResult(task=job.task.name, policy=job.spec.policy, seed=job.seed, shape_seed=100 + job.seed, success=ok,
                       failure=None if ok else "lid_not_seated", detail="", t_err_mm=1.0, r_err_deg=1.0,
                       pred_err_a_mm=est, pred_err_a_deg=0.0, pred_err_b_mm=est, pred_err_b_deg=0.0,
                       stage="assembled" if ok else "released")


@pytest.fixture
def fake_trials(fake_run_job, monkeypatch):
    return fake_run_job(_fake_result)


def _sweep(cfg):
    states = prepare(cfg)
    try:
        return sensor_lib.run_sensor_sweep(cfg, states)
    finally:
        close(states)


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_fake_sweep_writes_rows_summary_and_resumes(tmp_path, fake_trials, monkeypatch):
    out = tmp_path / "curves"
    cfg = _cfg(out, policy="oracle", scales=(0.0, 0.5, 2.0), trials=4)
    assert _sweep(cfg) == 12
    # every job carries the scaled preset: K = 0 the ideal render, K = 2 twice the calibration error
    models = {(j.seed, j.spec.sensor_model().extrinsic_translation_m) for j in fake_trials}
    assert {m for _, m in models} == {0.0, 0.5 * 0.002, 2 * 0.002} and len(fake_trials) == 12
    with open(out / "cup.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["scale"], r["successes"], r["n"]) for r in rows] == [("0", "4", "4"), ("0.5", "2", "4"), ("2", "2", "4")]
    assert rows[2]["fail_lid_not_seated"] == "2" and rows[0]["fail_lid_not_seated"] == "0"
    assert rows[2]["est_err_a_mm_median"] == "4.00" and rows[1]["sensor"] == "realistic"
    lo, hi = success_interval(2, 4)
    assert (float(rows[1]["ci_lo"]), float(rows[1]["ci_hi"])) == (round(lo, 4), round(hi, 4))
    summary = (out / "summary.md").read_text()
    assert "| cup | 4/4 | 2/4 | 2/4 | not reached (> K = 2) |" in summary
    assert f"| cup | 2 | 2/4 | {100 * lo:.0f}-{100 * hi:.0f}% | lid_not_seated 2 |" in summary
    assert "never reads the camera clouds" in summary  # the oracle's curve is flat by construction
    assert (out / "cup.png").stat().st_size > 5_000
    assert sorted(p.name for p in out.iterdir()) == ["cup.csv", "cup.json", "cup.png", "summary.md"]  # lock released

    monkeypatch.setattr(sensor_lib, "plot_task", lambda *a: None)  # plotted above; the rest is about the store
    fake_trials.clear()
    assert _sweep(cfg) == 0 and fake_trials == []  # the same sweep again: nothing to run
    bigger = _cfg(out, policy="oracle", scales=(0.0, 0.5, 2.0, 1.0), trials=5)
    _sweep(bigger)  # a new level and a new seed: only what is missing
    assert sorted((j.seed, j.spec.sensor_model() == get_sensor("realistic", 1.0)) for j in fake_trials) == \
        [(0, True), (1, True), (2, True), (3, True), (4, False), (4, False), (4, False), (4, True)]


def test_an_interrupted_sweep_keeps_its_finished_trials(tmp_path, monkeypatch):
    ran = []

    def two_then_interrupt(job, policies, on_tick=None):
        ran.append(job)
        if len(ran) > 2:
            raise KeyboardInterrupt
        return _fake_result(job)

    monkeypatch.setattr(runner, "run_job", two_then_interrupt)
    cfg = _cfg(tmp_path, policy="oracle")
    with pytest.raises(KeyboardInterrupt):
        _sweep(cfg)
    records = prepare(cfg, lock=False)["cup"].records
    assert [(r.scale, r.seed) for r in records] == [(0.0, 0), (0.0, 1)]
    assert task_rows(cfg, "cup", records)[0].n == 2


# ------------------------------------------------------------------------------------------- end to end
@pytest.mark.slow
def test_tiny_learned_sweep_writes_its_rows_and_resumes_without_new_trials(tmp_path, monkeypatch, capsys):
    out = tmp_path / "sensor"
    args = ["--task", "cup", "--sensor-noise", "0,1", "--sensor", "realistic", "--policy", "twobytwo", "--trials", "2",
            "--out", str(out)]
    assert sweep_main(args) == 0
    with open(out / "cup.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["scale"], r["n"]) for r in rows] == [("0", "2"), ("1", "2")]
    assert all(0 <= int(r["successes"]) <= 2 and r["est_err_a_mm_median"] for r in rows)
    store = json.loads((out / "cup.json").read_text())
    assert len(store["identity"]["policy_fingerprint"]) == 64 and store["identity"]["sensor"] == "realistic"
    assert sorted((t["scale"], t["seed"]) for t in store["trials"]) == [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert all(t["failure"] not in ("internal_error", "policy_error") for t in store["trials"])
    # the ideal render's estimate differs from the noisy one's: the sensor reached the policy
    by = {(t["scale"], t["seed"]): t for t in store["trials"]}
    assert by[(0, 0)]["pred_err_a_mm"] != by[(1, 0)]["pred_err_a_mm"]
    assert "| cup |" in (out / "summary.md").read_text() and "cup: K=0" in capsys.readouterr().out

    ran = []
    monkeypatch.setattr(runner, "run_job", lambda job, *a, **k: ran.append(job))
    before = (out / "cup.json").read_text()
    assert sweep_main(args) == 0
    assert ran == [] and (out / "cup.json").read_text() == before


def test_a_plug_store_from_before_the_outline_refinement_runs_again_and_the_summary_says_it_acts(tmp_path):
    """The refinement changes what the planner does with the plug's estimates, not the cup's: only the plug's identity
    records it (a schema-1 plug store from before it is refused without --fresh; the cup's stays valid), and the
    summary names it."""
    from simassembly.eval.sensor_sweep import summary_markdown

    cfg = _cfg(tmp_path, tasks=("plug", "cup"), policy="oracle")
    plug, cup = _identity(cfg, "plug", None), _identity(cfg, "cup", None)
    assert plug["outline_refinement"] is True and plug["versions"]["refinement"] == 1 and "outline_refinement" not in cup
    old_key = {"version": 1, "sweep": "sensor_noise", "task": "plug", "task_file_sha256": plug["task_file_sha256"],
               "policy": "oracle", "policy_options": [], "policy_fingerprint": None, "sensor": "realistic",
               "sensor_sha256": plug["sensor_sha256"], "perception_version": 3, "split": "test"}
    trial = _record(1.0, 0).to_json()
    (tmp_path / "plug.json").write_text(json.dumps({"key": old_key, "trials": [trial]}))
    (tmp_path / "cup.json").write_text(json.dumps({"key": {**old_key, "task": "cup", "task_file_sha256": cup["task_file_sha256"]},
                                                   "trials": [trial]}))
    with pytest.raises(ConfigError, match="outline_refinement: False in the file, True now.*--fresh"):
        prepare(cfg, lock=False)
    (tmp_path / "plug.json").write_text(json.dumps({"key": {**old_key, "outline_refinement": 1}, "trials": [trial]}))
    states = prepare(cfg, lock=False)
    assert [len(s.store) for s in states.values()] == [1, 1]
    text = summary_markdown(cfg, {n: ([], s) for n, s in states.items()})
    assert "outline refinement" in text and "acts on plug:" in text
