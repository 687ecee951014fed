"""Policy specs and options through a whole run: --policy-opt, resume keys, policy failures, lazy jobs, results files.

Outside policies live in a module written to a temporary folder on ``sys.path`` (as a user's package
would be), so these tests go through ``package.module:Factory`` exactly as ``run --policy`` does.
"""

import json
import sys
import textwrap

import pytest

import simassembly.eval.runner as runner
from simassembly.eval.results import summarize, task_file_digest
from simassembly.eval.spec import RunSpec
from simassembly.eval.trial import TrialResult, failed_result
from simassembly.outputs import write_json_atomic
from simassembly.policies import make_policy, parse_policy_options
from simassembly.run import main as run_main
from simassembly.tasks import get_task

FLAKY = '''
import os
import numpy as np
from simassembly.errors import PolicyError
from simassembly.policies import Policy, PosePrediction


class Flaky(Policy):
    """Fails (as a dead server would) on the seeds in $FLAKY_SEEDS; otherwise a fixed pose."""

    name = "flaky"
    fingerprint = "flaky-v1"

    def reseed(self, seed):
        self.seed = seed

    def predict(self, cloud_a, cloud_b):
        bad = {int(s) for s in os.environ.get("FLAKY_SEEDS", "").split(",") if s}
        if self.seed in bad:
            raise PolicyError(f"server gone at seed {self.seed}")
        return PosePrediction(np.eye(4), np.eye(4))


def make(task=None, tag="a"):
    return Flaky()
'''


@pytest.fixture
def outside(tmp_path, monkeypatch):
    pkg = tmp_path / "outside_pkg"
    pkg.mkdir()
    (pkg / "flaky_policy.py").write_text(textwrap.dedent(FLAKY))
    monkeypatch.syspath_prepend(str(pkg))
    yield "flaky_policy:make"
    sys.modules.pop("flaky_policy", None)


def _no_nan(text: str) -> dict:
    def refuse(token):
        raise AssertionError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def test_policy_options_parse_and_reject_duplicates():
    assert parse_policy_options(["b=2", "a=x=y"]) == (("a", "x=y"), ("b", "2"))
    for bad in (["novalue"], ["1x=2"], ["a=1", "a=2"]):
        with pytest.raises(Exception, match="--policy-opt"):
            parse_policy_options(bad)


def test_an_unknown_option_of_a_plugin_is_refused(outside, capsys):
    assert run_main(["--task", "bread", "--trials", "1", "--policy", outside, "--policy-opt", "colour=red"]) == 2
    err = capsys.readouterr().err
    assert "'colour'" in err and "tag" in err


def test_resume_is_keyed_by_policy_options_and_fingerprint(tmp_path, outside, capsys):
    out = tmp_path / "r.json"
    task = get_task("bread")
    cfg = RunSpec(task="bread", policy=outside, policy_options=(("tag", "a"),), trials=3)
    rs = [failed_result(task, outside, 0, "test", "dropped", "from the file")]
    write_json_atomic(out, summarize(cfg, rs, task_file_digest(task), "flaky-v1"))
    before = out.read_text()
    base = ["--task", "bread", "--trials", "3", "--policy", outside, "--resume", "--json", str(out)]
    assert run_main([*base, "--policy-opt", "tag=b"]) == 2
    assert "policy_options" in capsys.readouterr().err
    write_json_atomic(out, summarize(cfg, rs, task_file_digest(task), "another-model"))
    assert run_main([*base, "--policy-opt", "tag=a"]) == 2
    assert "fingerprint" in capsys.readouterr().err
    assert out.read_text() != before  # (rewritten by this test, not by the refused runs)


@pytest.mark.parametrize("mutate, needle", [
    (lambda t: t.update(success="no"), "success"),
    (lambda t: t.update(seed=True), "seed"),
    (lambda t: t.update(timings=None), "timings"),
    (lambda t: t.update(t_err_mm="abc"), "t_err_mm"),
    (lambda t: t.update(t_err_mm=float("inf")), "t_err_mm"),
    (lambda t: t.update(task="cup"), "cup"),
    (lambda t: t.update(policy="twobytwo"), "twobytwo"),
    (lambda t: t.update(success=True), "xor"),
    (lambda t: t.update(final_pose_a=[[1, 2]]), "final_pose_a"),
])
def test_resume_type_checks_every_trial_and_never_rewrites_a_bad_file(tmp_path, capsys, mutate, needle):
    out = tmp_path / "r.json"
    task = get_task("bread")
    cfg = RunSpec(task="bread", policy="oracle", trials=2)
    payload = summarize(cfg, [failed_result(task, "oracle", 0, "test", "dropped", "x")], task_file_digest(task))
    mutate(payload["trials"][0])
    out.write_text(json.dumps(payload))  # bare NaN/Infinity tokens included: what a hostile or old file holds
    before = out.read_text()
    assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "2", "--resume", "--json", str(out)]) == 2
    assert needle in capsys.readouterr().err
    assert out.read_text() == before


def test_results_files_are_standard_json(tmp_path):
    task = get_task("bread")
    cfg = RunSpec(task="bread", policy="oracle", trials=1)
    out = tmp_path / "r.json"
    write_json_atomic(out, summarize(cfg, [failed_result(task, "oracle", 0, "test", "internal_error", "x")], task.sha256))
    data = _no_nan(out.read_text())
    assert data["trials"][0]["t_err_mm"] is None


def test_jobs_are_made_as_they_run(monkeypatch, tmp_path, capsys):
    """A billion trials cost nothing up front: the third one is interrupted and the first two are kept."""
    calls = []
    task = get_task("bread")

    def fake(job, policies, on_tick=None):
        calls.append(job.seed)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return TrialResult(task.name, job.spec.policy, job.seed, 0, True, None, "", 0.0, 0.0)

    monkeypatch.setattr(runner, "run_job", fake)
    out = tmp_path / "r.json"
    assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "1000000000", "--json", str(out)]) == 130
    assert calls == [0, 1, 2]
    assert [t["seed"] for t in _no_nan(out.read_text())["trials"]] == [0, 1]


@pytest.mark.slow
def test_a_failing_policy_stops_the_run_keeps_what_finished_and_resume_goes_on(tmp_path, outside, monkeypatch, capsys):
    out = tmp_path / "r.json"
    args = ["--task", "bread", "--trials", "3", "--policy", outside, "--json", str(out)]
    monkeypatch.setenv("FLAKY_SEEDS", "1")
    assert run_main(args) == 1
    assert "the policy failed" in capsys.readouterr().err
    data = _no_nan(out.read_text())
    assert [(t["seed"], t["failure"]) for t in data["trials"]][1] == (1, "policy_error")
    assert data["n_trials"] == 1 and data["n_infrastructure_failures"] == 1  # not counted as a result
    monkeypatch.setenv("FLAKY_SEEDS", "")  # the server is back
    assert run_main([*args, "--resume"]) == 0
    data = _no_nan(out.read_text())
    assert [t["seed"] for t in data["trials"]] == [0, 1, 2] and data["n_infrastructure_failures"] == 0
    assert all(t["failure"] != "policy_error" for t in data["trials"])


@pytest.mark.slow
def test_on_policy_error_continue_goes_on_but_never_exits_0(tmp_path, outside, monkeypatch):
    out = tmp_path / "r.json"
    monkeypatch.setenv("FLAKY_SEEDS", "0")
    assert run_main(["--task", "bread", "--trials", "2", "--policy", outside, "--on-policy-error", "continue",
                     "--json", str(out)]) == 1
    data = _no_nan(out.read_text())
    assert [t["failure"] == "policy_error" for t in data["trials"]] == [True, False]
    assert data["n_trials"] == 1


@pytest.mark.slow
def test_pose_noise_shorthand_is_the_policy_option(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    base = ["--task", "cup", "--policy", "noisy-oracle", "--trials", "1", "--seed", "2"]
    assert run_main([*base, "--pose-noise", "5,3", "--json", str(a)]) == 0
    assert run_main([*base, "--policy-opt", "pose_noise=5,3", "--json", str(b)]) == 0
    ta, tb = (json.loads(p.read_text()) for p in (a, b))
    assert ta["config"]["policy_options"] == tb["config"]["policy_options"] == [["pose_noise", "5,3"]]
    assert ta["trials"][0]["final_pose_a"] == tb["trials"][0]["final_pose_a"]


def test_default_policy_is_the_network():
    assert RunSpec(task="bread").policy == "twobytwo"
    p = make_policy("twobytwo", task="bread")
    assert p.name == "twobytwo" and not p.uses_ground_truth
    assert isinstance(p.fingerprint, str) and len(p.fingerprint) == 64  # the checkpoint's SHA-256


@pytest.mark.slow
def test_compare_and_regress_take_any_policy_spec_with_options(tmp_path, outside, capsys):
    from simassembly import compare, regress

    out = tmp_path / "cmp"
    args = ["--tasks", "bread", "--trials", "1", "--policies", f"flaky={outside}", "--policy-opt", "flaky:tag=b",
            "--no-pose", "--out", str(out), "--workers", "1"]
    assert compare.main(args) == 0
    assert "| flaky | " in (out / "robot.md").read_text() and f"`{outside}`, tag=b" in (out / "robot.md").read_text()
    assert compare.main([*args[:6], "--policy-opt", "flaky:colour=red", *args[8:]]) == 2
    assert "'colour'" in capsys.readouterr().err
    baseline = tmp_path / "baseline.json"
    baseline.write_text(json.dumps({"tolerance": 0, "flaky": {"policy": outside, "options": {"tag": "b"},
                                                             "bread": {"seed": 0, "trials": 1, "successes": 0}}}))
    assert regress.main(["--baseline", str(baseline), "--workers", "1"]) == 0
    baseline.write_text(json.dumps({"flaky": {"policy": outside, "options": {"colour": "red"},
                                              "bread": {"seed": 0, "trials": 1, "successes": 0}}}))
    assert regress.main(["--baseline", str(baseline), "--workers", "1"]) == 2
