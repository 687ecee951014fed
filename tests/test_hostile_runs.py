"""The front ends refuse bad outputs and a broken renderer before any trial runs (exit 2, nothing written)."""

import json
import os
import subprocess
import sys

import pytest

from simassembly import compare, regress
from simassembly.outputs import ResultsLock
from simassembly.run import main as run_main


def test_a_second_run_on_the_same_results_file_is_refused(tmp_path, capsys):
    out = tmp_path / "r.json"
    with ResultsLock(out):
        assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "1", "--json", str(out)]) == 2
    assert "another run" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("make, needle", [
    (lambda p: p.mkdir(), "folder"),
    (lambda p: os.mkfifo(p), "FIFO"),
])
def test_run_refuses_a_results_path_that_is_not_a_regular_file(tmp_path, capsys, make, needle):
    out = tmp_path / "r.json"
    make(out)
    assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "1", "--json", str(out)]) == 2
    assert needle in capsys.readouterr().err


def test_run_under_a_file_is_refused_before_any_trial(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "1", "--json", str(blocker / "r.json")]) == 2
    assert str(blocker) in capsys.readouterr().err


@pytest.mark.slow
def test_run_writes_through_a_link_instead_of_replacing_it(tmp_path):
    target, link = tmp_path / "target.json", tmp_path / "link.json"
    link.symlink_to(target)
    assert run_main(["--task", "bread", "--policy", "noisy-oracle", "--pose-noise", "300,0", "--trials", "1",
                     "--json", str(link)]) == 0
    assert link.is_symlink() and json.loads(target.read_text())["n_trials"] == 1


def test_regress_checks_its_outputs_before_the_gate(tmp_path, capsys):
    baseline = tmp_path / "b.json"
    baseline.write_text(json.dumps({"oracle": {"bread": {"seed": 0, "trials": 1, "successes": 1}}}))
    assert regress.main(["--baseline", str(baseline), "--json", str(tmp_path), "--workers", "1"]) == 2
    assert "--json" in capsys.readouterr().err
    os.mkfifo(tmp_path / "fifo")
    assert regress.main(["--baseline", str(baseline), "--json", str(tmp_path / "fifo"), "--workers", "1"]) == 2


def test_compare_refuses_an_out_that_is_a_file(tmp_path, capsys):
    f = tmp_path / "out"
    f.write_text("x")
    assert compare.main(["--tasks", "bread", "--policies", "oracle", "--out", str(f), "--no-pose"]) == 2
    assert "--out" in capsys.readouterr().err


@pytest.mark.slow  # three fresh interpreters: a few seconds each
@pytest.mark.parametrize("module, args", [
    ("simassembly.run", ["--task", "bread", "--policy", "oracle", "--trials", "1"]),
    ("simassembly.regress", ["--tasks", "bread", "--policies", "oracle"]),
    ("simassembly.compare", ["--tasks", "bread", "--policies", "oracle", "--no-pose"]),
])
def test_a_bad_gl_backend_is_a_clear_error_in_every_command(tmp_path, module, args):
    env = {**os.environ, "MUJOCO_GL": "bogus"}
    extra = ["--out", str(tmp_path / "o")] if module.endswith("compare") else []
    p = subprocess.run([sys.executable, "-m", module, *args, *extra], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    assert "MUJOCO_GL='bogus'" in p.stderr and "egl" in p.stderr and "Traceback" not in p.stderr


def test_bench_pose_refuses_a_bad_policy_or_sensor_before_it_builds_or_writes_data(tmp_path, capsys):
    from simassembly.bench_pose import main as bench_pose_main

    data = tmp_path / "data"
    assert bench_pose_main(["--task", "bread", "--policy", "nope", "--data", str(data)]) == 2
    assert "unknown policy" in capsys.readouterr().err
    assert bench_pose_main(["--task", "bread", "--sensor", "nope", "--data", str(data)]) == 2
    assert "nope" in capsys.readouterr().err
    assert not data.exists()
