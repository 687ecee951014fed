"""Runs that survive faults: bad input exits 2 without touching results, kill/Ctrl-C + --resume, unstable trials, workers."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import simassembly.eval.runner as run_mod
from simassembly.eval.results import summarize, task_file_digest
from simassembly.eval.spec import RunSpec
from simassembly.eval.trial import failed_result
from simassembly.outputs import write_json_atomic
from simassembly.run import main as run_main
from simassembly.tasks import get_task

REPO = Path(__file__).resolve().parent.parent


def _env() -> dict:
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONUNBUFFERED": "1"}


def _trials(path: Path) -> list[dict]:
    try:
        return json.loads(path.read_text())["trials"]
    except (FileNotFoundError, json.JSONDecodeError, KeyError):
        return []


def _fake_results(path: Path, cfg: RunSpec, seeds, detail="from the file") -> str:
    """A results file as a run of ``cfg`` would have left it, with placeholder trials (no physics)."""
    task = get_task(cfg.task)
    rs = [failed_result(task, cfg.policy, s, cfg.split, "dropped", detail) for s in seeds]
    write_json_atomic(path, summarize(cfg, rs, task_file_digest(task)))
    return path.read_text()


@pytest.mark.parametrize("flags, needles", [
    (["--trials", "0"], ["--trials 0", ">= 1"]),
    (["--workers", "-2"], ["--workers -2", "1..64"]),
    (["--workers", "0"], ["--workers 0"]),
    (["--video", "V", "--video-size", "big"], ["big", "WIDTHxHEIGHT"]),
    (["--split", "val"], ["val", "test", "train"]),
    (["--policy", "magic"], ["magic", "noisy-oracle"]),
])
def test_bad_flags_exit_2_and_leave_results_alone(tmp_path, capsys, flags, needles):
    out = tmp_path / "r.json"
    before = _fake_results(out, RunSpec(task="cup", policy="oracle"), [0])
    assert run_main(["--task", "cup", "--json", str(out), *flags]) == 2
    err = capsys.readouterr().err
    assert all(n in err for n in needles), err
    assert out.read_text() == before


def test_resume_needs_json_and_a_readable_results_file(tmp_path, capsys):
    assert run_main(["--task", "cup", "--resume"]) == 2
    assert "--out" in capsys.readouterr().err
    missing = tmp_path / "none.json"
    assert run_main(["--task", "cup", "--resume", "--json", str(missing)]) == 2
    assert "does not exist" in capsys.readouterr().err and not missing.exists()
    for text, needle in (('{"task": "cup", "tri', "not readable JSON"), ('[1, 2]', "not a simassembly trial store")):
        bad = tmp_path / "bad.json"
        bad.write_text(text)
        assert run_main(["--task", "cup", "--resume", "--json", str(bad)]) == 2
        err = capsys.readouterr().err
        assert needle in err and str(bad) in err
        assert bad.read_text() == text


def test_resume_refuses_another_run(tmp_path, capsys):
    out = tmp_path / "r.json"
    before = _fake_results(out, RunSpec(task="bread", trials=3, policy="oracle"), [0])
    for flags, needle in ((["--task", "cup"], "'bread' in the file, 'cup' now"),
                          (["--task", "bread", "--policy", "noisy-oracle"], "'oracle' in the file, 'noisy-oracle' now"),
                          (["--task", "bread", "--seed", "5"], "seed: 0 in the file, 5 now")):
        assert run_main(["--policy", "oracle", *flags, "--trials", "3", "--resume", "--json", str(out)]) == 2
        assert needle in capsys.readouterr().err
    _fake_results(out, RunSpec(task="bread", trials=3, policy="oracle"), [0, 2])
    assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "2", "--resume", "--json", str(out)]) == 2
    assert "seed 2" in capsys.readouterr().err
    out.write_text(before)


@pytest.mark.slow
def test_resume_skips_seeds_in_the_file(tmp_path):
    out = tmp_path / "r.json"
    _fake_results(out, RunSpec(task="bread", trials=2, policy="oracle"), [0])
    assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "2", "--resume", "--json", str(out)]) == 0
    trials = _trials(out)
    assert [t["seed"] for t in trials] == [0, 1]
    assert trials[0]["detail"] == "from the file"  # kept, not rerun
    assert trials[1]["success"]


def test_malformed_task_file_exit_2(tmp_path, monkeypatch, capsys):
    tasks = tmp_path / "tasks"
    tasks.mkdir()
    good = (REPO / "tasks" / "bread.toml").read_text()
    (tasks / "bread.toml").write_text(good.replace('mount = "table"', 'mount = "ceiling"'))
    (tasks / "cup.toml").write_text("name = 'cup'\n[split\n")
    monkeypatch.setenv("SIMASSEMBLY_TASKS_DIR", str(tasks))
    out = tmp_path / "r.json"
    out.write_text("keep me")
    assert run_main(["--task", "bread", "--trials", "1", "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert "ceiling" in err and "table" in err and "wall" in err and "bread.toml" in err
    assert run_main(["--task", "cup", "--trials", "1", "--json", str(out)]) == 2
    assert "cup.toml" in capsys.readouterr().err
    assert run_main(["--task", "plug", "--trials", "1"]) == 2
    err = capsys.readouterr().err
    assert "plug" in err and "bread" in err and "cup" in err
    assert out.read_text() == "keep me"


@pytest.mark.slow
def test_unstable_trial_is_a_recorded_failure_and_the_run_goes_on(tmp_path, monkeypatch):
    real = run_mod.run_trial

    def nan_on_seed_0(task, policy, seed, on_tick=None, **kw):
        ticks = [0]

        def inject(scene):  # the state blows up 0.5 s into the trial
            ticks[0] += 1
            if seed == 0 and ticks[0] == 50:
                scene.data.qvel[0] = math.nan
            if on_tick is not None:
                on_tick(scene)
        return real(task, policy, seed, on_tick=inject, **kw)

    monkeypatch.setattr(run_mod, "run_trial", nan_on_seed_0)
    out = tmp_path / "r.json"
    assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "2", "--json", str(out)]) == 0
    t0, t1 = _trials(out)
    assert not t0["success"] and t0["failure"] == "unstable" and "NaN" in t0["detail"]
    assert t1["success"] and t1["seed"] == 1


@pytest.mark.slow
def test_killed_run_resumes_with_every_seed_once(tmp_path):
    out = tmp_path / "r.json"
    cmd = [sys.executable, "-m", "simassembly.run", "--task", "bread", "--policy", "oracle", "--trials", "3", "--json", str(out)]
    p = subprocess.Popen(cmd, cwd=REPO, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while not _trials(out) and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        p.send_signal(signal.SIGKILL)
    finally:
        p.wait(timeout=30)
    first = _trials(out)
    assert first, "no trial finished before the kill"
    done = subprocess.run([*cmd, "--resume"], cwd=REPO, env=_env(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    final = _trials(out)
    assert [t["seed"] for t in final] == [0, 1, 2]
    assert final[: len(first)] == first  # finished trials kept as they were


def _interrupted_run(tmp_path: Path, interrupt) -> tuple[subprocess.Popen, str, list[dict], set[int]]:
    """A 6-trial oracle run with 2 workers, in its own process group like a shell job, ``interrupt(p)`` called once
    its first trial is written: the process, its stderr, the trials kept and every worker process seen."""
    out = tmp_path / "r.json"
    cmd = [sys.executable, "-m", "simassembly.run", "--task", "bread", "--policy", "oracle", "--trials", "6", "--workers", "2",
           "--json", str(out)]
    p = subprocess.Popen(cmd, cwd=REPO, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    workers: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while not _trials(out) and p.poll() is None and time.monotonic() < deadline:
            workers |= _children(p.pid)
            time.sleep(0.05)
        workers |= _children(p.pid)
        interrupt(p)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    return p, err, _trials(out), workers


def _check_interrupted(p: subprocess.Popen, err: str, trials: list[dict]) -> None:
    if len(trials) < 6:  # interrupted before the end (the usual case)
        assert p.returncode == 130, err[-2000:]
        assert "--resume" in err and f"{len(trials)} of 6 trials finished" in err
    assert len({t["seed"] for t in trials}) == len(trials) >= 1


@pytest.mark.slow
def test_ctrl_c_with_workers_keeps_finished_trials(tmp_path):
    # Ctrl-C reaches the whole process group: the parent and the workers
    p, err, trials, _ = _interrupted_run(tmp_path, lambda p: os.killpg(p.pid, signal.SIGINT))
    _check_interrupted(p, err, trials)


def _children(pid: int) -> set[int]:
    """The live child processes of ``pid`` (Linux /proc)."""
    kids: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids |= {int(x) for x in (task / "children").read_text().split()}
        except OSError:
            pass
    return kids


@pytest.mark.slow
def test_sigterm_to_the_parent_alone_ends_its_workers_and_keeps_finished_trials(tmp_path):
    """A scheduler's or a timeout's SIGTERM reaches the parent only: it ends as Ctrl-C does, workers included
    (Python's default would end the parent and leave the spawned workers running)."""
    p, err, trials, workers = _interrupted_run(tmp_path, lambda p: p.send_signal(signal.SIGTERM))
    _check_interrupted(p, err, trials)
    assert workers, "no worker process was seen"
    deadline = time.monotonic() + 10
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    alive = [w for w in workers if _alive(w)]
    assert not alive, f"workers {alive} outlived the run"


def _alive(pid: int) -> bool:
    return Path(f"/proc/{pid}").exists() and "zombie" not in _state(pid)


def _state(pid: int) -> str:
    try:
        return next((line for line in Path(f"/proc/{pid}/status").read_text().splitlines() if line.startswith("State:")), "").lower()
    except OSError:
        return "zombie"


def _comparable(path: Path) -> list[str]:
    return [json.dumps({k: v for k, v in t.items() if k != "timings"}, sort_keys=True) for t in _trials(path)]


@pytest.mark.slow
def test_workers_give_the_serial_results_in_seed_order(tmp_path):
    args = ["--task", "bread", "--policy", "noisy-oracle", "--pose-noise", "3,2", "--trials", "2", "--seed", "6"]
    assert run_main([*args, "--json", str(tmp_path / "serial.json")]) == 0
    assert run_main([*args, "--workers", "2", "--json", str(tmp_path / "par.json")]) == 0
    serial, par = _comparable(tmp_path / "serial.json"), _comparable(tmp_path / "par.json")
    assert [json.loads(t)["seed"] for t in par] == [6, 7]
    assert par == serial
