"""The Python API (simassembly.evaluate, Evaluation) and the one command (simassembly <command>)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import simassembly
from simassembly.__main__ import COMMANDS
from simassembly.__main__ import main as command_main
from simassembly.errors import ConfigError
from simassembly.eval import runner
from simassembly.eval.trial import TrialResult, trial_shape_seed
from simassembly.policies import Policy, PosePrediction, make_policy

REPO = Path(__file__).resolve().parents[1]


class Mine(Policy):
    """A caller's policy object: records that it was used, and whether anyone closed it."""

    name = "my net"
    fingerprint = "mine-v1"

    def __init__(self):
        self.closed = False

    def predict(self, cloud_a, cloud_b):
        return PosePrediction(np.eye(4), np.eye(4))

    def close(self):
        self.closed = True


@pytest.fixture
def fake_trials(monkeypatch):
    """Trials without physics: seed s succeeds when s is even; the policy each trial got is kept."""
    used = []

    def fake(job, policies, on_tick=None):
        key = (job.spec.policy, job.spec.policy_options, job.task.name)
        used.append((job.seed, policies.get(key), job.spec.sensor))
        ok = job.seed % 2 == 0
        shape = trial_shape_seed(job.task, job.seed, job.spec.split)  # what a real trial of the seed records
        return TrialResult(job.task.name, job.spec.policy, job.seed, shape, ok, None if ok else "missed_grasp", "", 0.0, 0.0,
                           stage="assembled" if ok else "none")

    monkeypatch.setattr(runner, "run_job", fake)
    return used


def test_a_policy_object_runs_in_this_process_with_the_cli_defaults(fake_trials):
    mine = Mine()
    ev = simassembly.evaluate(mine, tasks=["bread", "cup"], trials=3, seed=4)
    assert [s for s, _, _ in fake_trials] == [4, 5, 6, 4, 5, 6]
    assert all(p.inner is mine for _, p, _ in fake_trials) and not mine.closed  # behind the policy boundary, still the caller's
    assert {sensor for _, _, sensor in fake_trials} == {"realistic"}  # the CLI's default sensor
    assert ev.tasks == ["bread", "cup"] and (ev.successes, ev.n_trials) == (4, 6)
    assert [t.seed for t in ev.trials("cup")] == [4, 5, 6] and ev.runs[0]["policy"] == "object://my-net"
    table = ev.table()
    assert "| bread | object://my-net | realistic | 2/3 | 67% |" in table and "missed_grasp x1" in table
    assert "| all | | | 4/6 | 67% |" in table
    assert ev.runs[0]["identity"]["policy_fingerprint"] == "mine-v1"


@pytest.mark.parametrize(("call", "needle"), [
    (lambda: simassembly.evaluate(Mine(), workers=2), "workers=2"),
    (lambda: simassembly.evaluate(type("Peek", (Mine,), {"uses_ground_truth": True})()), "uses_ground_truth"),
    (lambda: simassembly.evaluate("oracle", tasks=["nosuch"]), "nosuch"),
    (lambda: simassembly.evaluate("oracle", tasks=[]), "at least one task"),
    (lambda: simassembly.evaluate("oracle", trials=0), "--trials 0"),
    (lambda: simassembly.evaluate("oracle", sensor="lidar"), "lidar"),
    (lambda: simassembly.evaluate(42), "expected a policy spec"),
])
def test_bad_arguments_are_refused_before_any_trial(fake_trials, call, needle):
    with pytest.raises(ConfigError, match=needle):
        call()
    assert fake_trials == []


def test_an_in_process_spec_is_never_built(tmp_path):
    with pytest.raises(ConfigError, match="workers=1"):
        make_policy("object://my-net", task="cup")


def test_out_keeps_results_files_that_the_next_call_continues(fake_trials, tmp_path):
    simassembly.evaluate("oracle", tasks="bread", trials=2, sensor="ideal", out=tmp_path)
    assert len(fake_trials) == 2
    ev = simassembly.evaluate("oracle", tasks="bread", trials=3, sensor="ideal", out=tmp_path)
    assert [s for s, _, _ in fake_trials] == [0, 1, 2] and ev.n_trials == 3  # only the missing seed ran
    saved = json.loads((tmp_path / "bread.json").read_text())
    assert saved["schema"] == "simassembly.trials" and saved["n_trials"] == 3 and saved["sensor"] == "ideal"
    with pytest.raises(ConfigError, match="sensor: 'ideal' in the file, 'realistic' now"):
        simassembly.evaluate("oracle", tasks="bread", trials=3, out=tmp_path)
    simassembly.evaluate("oracle", tasks="bread", trials=1, out=tmp_path, fresh=True)
    assert json.loads((tmp_path / "bread.json").read_text())["sensor"] == "realistic"


def test_an_evaluation_saves_and_loads_in_the_results_file_format(fake_trials, tmp_path):
    ev = simassembly.evaluate(Mine(), tasks=["bread"], trials=2)
    paths = ev.save(tmp_path / "mine")
    assert paths == [tmp_path / "mine" / "bread.json"]
    again = simassembly.Evaluation.load(paths)
    assert again.table() == ev.table() and [t.seed for t in again.trials()] == [0, 1]
    from simassembly.eval.report import write_report

    assert write_report(list(again.runs), tmp_path / "rep").exists()  # the report reads it as it reads run's files
    (tmp_path / "bad.json").write_text('{"trials": []}')
    with pytest.raises(ConfigError, match="not a results document"):
        simassembly.Evaluation.load([tmp_path / "bad.json"])


# ----------------------------------------------------------------------------- one command
def test_the_command_lists_and_dispatches_every_module(capsys):
    assert command_main(["--help"]) == 0
    listed = capsys.readouterr().out
    for name, (module, _) in COMMANDS.items():
        assert f"  {name} " in listed and (REPO / "simassembly" / f"{module}.py").is_file()
    shipped = {p.stem for p in (REPO / "simassembly").glob("*.py")} - {"__init__", "__main__", "api", "cli", "errors", "geometry",
                                                                     "hardware", "outputs", "plugins", "pointclouds", "provenance",
                                                                     "seeding", "envs", "dm_envs"}
    assert shipped == {module for module, _ in COMMANDS.values()}  # every front end has a command
    assert command_main(["frobnicate"]) == 2 and "valid choices: run, compare" in capsys.readouterr().err
    assert command_main(["run", "--task", "nosuch", "--policy", "oracle"]) == 2
    assert "nosuch" in capsys.readouterr().err


def test_the_console_script_is_installed_and_runs():
    exe = Path(sys.executable).with_name("simassembly")
    proc = subprocess.run([str(exe) if exe.exists() else sys.executable, *([] if exe.exists() else ["-m", "simassembly"]),
                           "--help"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "bench-scan-accuracy" in proc.stdout


@pytest.mark.slow
def test_the_api_and_the_cli_give_the_same_trials(tmp_path):
    """The same words, the same numbers: evaluate() and run --out agree seed by seed."""
    from simassembly.run import main as run_main

    ev = simassembly.evaluate("oracle", tasks=["plug"], trials=3, seed=2)
    assert run_main(["--task", "plug", "--policy", "oracle", "--trials", "3", "--seed", "2", "--out", str(tmp_path / "r.json")]) == 0
    cli = json.loads((tmp_path / "r.json").read_text())
    strip = lambda ts: [{k: v for k, v in t.items() if k != "timings"} for t in ts]  # noqa: E731
    assert strip(ev.runs[0]["trials"]) == strip(cli["trials"]) and ev.runs[0]["identity"] == cli["identity"]
