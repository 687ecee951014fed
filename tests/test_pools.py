"""Where trials run: the local pool (this process + spawned workers) and Ray actors give the serial
outcomes, keep their workers across calls, stream results, and fail loudly when a worker dies."""

from __future__ import annotations

import json
import os
import signal
import time

import pytest

from simassembly.errors import ConfigError
from simassembly.eval.backends import check_backend, open_pool
from simassembly.eval.runner import LocalPool, TrialJob, WorkerDiedError, execute_jobs
from simassembly.eval.spec import RunSpec
from simassembly.run import main as run_main
from simassembly.tasks import get_task


def _outcomes(results):
    return sorted((r.seed, r.success, r.failure, r.stage) for r in results)


@pytest.fixture(scope="module")
def serial_bread():
    spec = get_task("bread")
    got = []
    execute_jobs([TrialJob(spec, _oracle(spec), s) for s in range(4)], 1, lambda j, r: got.append(r))
    return _outcomes(got)


# ----------------------------------------------------------------------------- argument checks (fast)
@pytest.mark.parametrize("backend, workers, address, needles", [
    ("dask", None, None, ["dask", "local", "ray"]),
    ("local", 0, None, ["--workers 0", "1..64"]),
    ("local", 65, None, ["--workers 65", "1..64"]),
    ("local", None, "10.0.0.1:6379", ["--address 10.0.0.1:6379", "--backend ray"]),
    ("ray", 0, None, ["--workers 0", "1..4096"]),
    ("ray", None, "no-port", ["no-port", "HOST:PORT", "auto"]),
    ("ray", None, "127.0.0.1:99999", ["127.0.0.1:99999", "HOST:PORT"]),
    ("ray", None, "", ["--address", "HOST:PORT"]),
])
def test_check_backend_names_the_bad_value_and_the_choices(backend, workers, address, needles):
    with pytest.raises(ConfigError) as err:
        check_backend(backend, workers, address)
    assert all(n in str(err.value) for n in needles), str(err.value)


def test_an_address_nobody_answers_is_refused_in_seconds_not_minutes():
    import socket

    with socket.socket() as s:  # a port that was free a moment ago: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=f"127.0.0.1:{port}: no Ray head answers"):
        check_backend("ray", None, f"127.0.0.1:{port}")
    assert time.perf_counter() - t0 < 10


@pytest.mark.parametrize("flags, needles", [
    (["--backend", "spark"], ["spark", "local, ray"]),
    (["--address", "1.2.3.4:6379"], ["--address", "--backend ray"]),
    (["--backend", "ray", "--address", "nowhere"], ["nowhere", "HOST:PORT"]),
])
def test_run_exits_2_on_a_bad_backend_before_any_work(flags, needles, tmp_path, capsys):
    out = tmp_path / "r.json"
    assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "1", "--json", str(out), *flags]) == 2
    err = capsys.readouterr().err
    assert all(n in err for n in needles), err
    assert not out.exists()


def test_local_pool_validates_its_worker_count():
    for bad in (0, -1, 65, 1.5, True, "2"):
        with pytest.raises(ConfigError, match="workers"):
            LocalPool(bad)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- local pool (slow)
@pytest.mark.slow
def test_local_pool_keeps_its_workers_across_calls_and_gives_serial_outcomes(serial_bread):
    spec = get_task("bread")
    with LocalPool(2) as pool:
        first, second = [], []
        pool.run([TrialJob(spec, _oracle(spec), s) for s in range(2)], lambda j, r: first.append(r))
        pids = set(pool._executor._processes)
        pool.run([TrialJob(spec, _oracle(spec), s) for s in range(2, 4)], lambda j, r: second.append(r))
        assert set(pool._executor._processes) == pids and len(pids) == 1  # the same spawned worker: imported once
    assert _outcomes(first + second) == serial_bread


@pytest.mark.slow
def test_local_pool_reports_a_killed_worker_with_the_lost_seeds():
    spec = get_task("bread")
    pool = LocalPool(2)
    got = []

    def kill_worker_on_first_result(job, r):
        got.append(r.seed)
        if len(got) == 1:
            for pid in list(pool._executor._processes):
                os.kill(pid, signal.SIGKILL)

    with pytest.raises(WorkerDiedError, match="seeds"):
        pool.run([TrialJob(spec, _oracle(spec), s) for s in range(8)], kill_worker_on_first_result)
    pool.close()
    assert len(got) < 8


def test_a_local_ray_instance_gets_no_more_workers_than_the_machine_has_cpus():
    from simassembly.eval.ray_backend import RayPool, local_cpus

    with pytest.raises(ConfigError, match=rf"--workers {local_cpus() + 1}: .*this machine has {local_cpus()}"):
        RayPool(workers=local_cpus() + 1)  # refused before Ray is imported or started


@pytest.mark.slow
def test_run_reports_a_worker_killed_mid_run_and_keeps_the_finished_trials(tmp_path):
    """kill -9 of a spawned worker while the run goes on: the documented message, exit 1, no traceback, and the
    trials that finished are in the results file for --resume."""
    import subprocess
    import sys

    out = tmp_path / "r.json"
    proc = subprocess.Popen([sys.executable, "-m", "simassembly.run", "--task", "bread", "--trials", "8", "--workers", "2",
                             "--sensor", "ideal", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:  # the first trials finished: the worker is busy
            if out.exists() and len(json.loads(out.read_text() or "{}").get("trials", [])) >= 2:
                break
            time.sleep(0.5)
        workers = []
        for child in open(f"/proc/{proc.pid}/task/{proc.pid}/children").read().split():
            cmd = open(f"/proc/{child}/cmdline").read()
            if "multiprocessing" in cmd and "resource_tracker" not in cmd:
                workers.append(int(child))
        assert workers, "no spawned worker found"
        os.kill(workers[0], signal.SIGKILL)
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err
    assert "a worker process died" in err and "did not finish" in err and "Traceback" not in err, err
    kept = json.loads(out.read_text())["trials"]
    assert 2 <= len(kept) < 8 and all(t["failure"] != "internal_error" for t in kept)


# ----------------------------------------------------------------------------- Ray (slow)
@pytest.mark.slow
def test_ray_pool_streams_the_serial_outcomes_and_stops_its_instance(serial_bread):
    ray = pytest.importorskip("ray")
    spec = get_task("bread")
    got, when = [], []
    with open_pool("ray", 2) as pool:
        assert pool.workers == 2
        pool.run([TrialJob(spec, _oracle(spec), s) for s in range(4)], lambda j, r: (got.append(r), when.append(time.perf_counter())))
    assert _outcomes(got) == serial_bread
    assert when == sorted(when) and len(set(when)) == 4  # one callback per trial as it ends, not one batch at the end
    assert not ray.is_initialized()  # the local instance this command started is stopped


@pytest.mark.slow
def test_ray_pool_reports_a_dead_actor_with_the_lost_seeds():
    pytest.importorskip("ray")
    spec = get_task("bread")
    pool = open_pool("ray", 2)
    got = []

    def kill_actors_on_first_result(job, r):
        got.append(r.seed)
        if len(got) == 1:
            for actor in pool._actors:
                pool._ray.kill(actor)

    try:
        with pytest.raises(WorkerDiedError, match="Ray worker died.*seeds"):
            pool.run([TrialJob(spec, _oracle(spec), s) for s in range(8)], kill_actors_on_first_result)
    finally:
        pool.close()
    assert len(got) < 8


@pytest.mark.slow
def test_run_on_ray_writes_the_results_file_and_resumes_it(tmp_path, serial_bread):
    pytest.importorskip("ray")
    out = tmp_path / "ray.json"
    args = ["--task", "bread", "--policy", "oracle", "--backend", "ray", "--workers", "2", "--json", str(out)]
    assert run_main([*args, "--trials", "2"]) == 0
    assert [t["seed"] for t in json.loads(out.read_text())["trials"]] == [0, 1]
    assert run_main([*args, "--trials", "4", "--resume"]) == 0
    trials = json.loads(out.read_text())["trials"]
    assert sorted((t["seed"], t["success"], t["failure"], t["stage"]) for t in trials) == serial_bread


# ----------------------------------------------------------------------------- the benchmarks' own checks (fast)
@pytest.mark.parametrize("argv", [["--trials", "0"], ["--workers", "1"], ["--task", "nosuch"]])
def test_bench_pool_exits_2_on_bad_input(argv, capsys):
    from simassembly.bench_pool import main

    assert main(argv) == 2
    assert "error:" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["--trials", "50"], ["--every", "0"], ["--tasks", "nosuch"], ["--tasks", ","]])
def test_bench_soak_exits_2_on_bad_input(argv, capsys):
    from simassembly.bench_soak import main

    assert main(argv) == 2
    assert "error:" in capsys.readouterr().err


def _oracle(task) -> RunSpec:
    return RunSpec(task=task.name, policy="oracle")
