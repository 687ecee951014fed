"""Benchmark: how much faster trials run on a pool (local processes or Ray) than serially.

    python -m simassembly.bench_pool [--task bread] [--policy oracle] [--trials 20] [--repeats 3]
        [--workers 2] [--backend ray [--address HOST:PORT]]

Two figures per configuration, each the median of ``--repeats`` runs, the configurations taken in
turn within each repeat so that a noisy machine slows them alike:

* **whole command**: wall time of ``python -m simassembly.run ... --trials N`` in a fresh process,
  start-up (imports, task check, spawning or starting Ray) included;
* **warm**: wall time of the same N trials on a pool that already ran ``2 x workers`` other trials
  (seeds 100000+), in this process.

Serial and ``--workers`` local processes are always timed; ``--backend ray`` times a Ray pool too (a local
Ray instance, or the cluster at ``--address``). Speed-ups are serial time over pool time. Between repeats
it also measures the machine's own ceiling: how much faster ``--workers`` processes of a CPU-bound loop run
than one (a shared host's cores may not scale). Every run's per-seed outcomes (success, failure reason,
stage) are compared with the serial run's: a difference is an error (exit 1), not a slower number.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import closing
from pathlib import Path

from .cli import add_old_spelling
from .errors import ConfigError, SimAssemblyError
from .eval.backends import add_backend_arguments, check_backend, open_pool
from .eval.runner import TrialJob, execute_jobs
from .eval.spec import RunSpec
from .tasks import get_task

WARM_SEED = 100_000  # the warm-up trials' seeds, far from the timed ones


def _outcomes(trials: list[dict]) -> list[tuple]:
    return [(t["seed"], t["success"], t["failure"], t.get("stage")) for t in sorted(trials, key=lambda t: t["seed"])]


def whole_command(task: str, policy: str, trials: int, workers: int, backend: str, out: Path,
                  address: str | None = None) -> tuple[float, list[tuple]]:
    """Wall seconds of one ``simassembly.run`` in a fresh process, and its per-seed outcomes."""
    cmd = [sys.executable, "-m", "simassembly.run", "--task", task, "--policy", policy, "--trials", str(trials),
           "--workers", str(workers), "--backend", backend, "--out", str(out), "--fresh"]
    if address is not None:
        cmd += ["--address", address]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SimAssemblyError(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr[-2000:]}")
    return wall, _outcomes(json.loads(out.read_text())["trials"])


def warm(task: str, policy: str, trials: int, workers: int, backend: str,
         address: str | None = None) -> tuple[float, list[tuple]]:
    """Wall seconds of ``trials`` trials on a pool warmed by ``2 x workers`` others, and their outcomes."""
    spec = get_task(task)
    run = RunSpec(task=spec.name, policy=policy)
    with closing(open_pool(backend, workers, address)) as pool:
        warmup = [TrialJob(spec, run, WARM_SEED + i) for i in range(2 * workers)]
        execute_jobs(warmup, workers, lambda j, r: None, pool=pool)
        got = []
        t0 = time.perf_counter()
        execute_jobs([TrialJob(spec, run, s) for s in range(trials)], workers, lambda j, r: got.append(r.to_json()), pool=pool)
        return time.perf_counter() - t0, _outcomes(got)


def _spin(n: int) -> float:
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t0


def cpu_ceiling(workers: int, n: int = 10_000_000) -> float:
    """How many times one process's throughput ``workers`` processes of a CPU-bound Python loop reach here:
    the most any pool can gain on this machine now (a shared or oversubscribed host gives less than ``workers``)."""
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(workers) as pool:
        pool.map(_spin, [1000] * workers)  # started
        one = _spin(n)
        many = pool.map(_spin, [n] * workers)
    return workers * one / max(many)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m simassembly.bench_pool", description=__doc__.split("\n")[0])
    p.add_argument("--task", default="bread", help="the task (one) [bread]")
    p.add_argument("--policy", default="oracle", help="policy of the timed trials [oracle]")
    p.add_argument("--trials", type=int, default=20, help="trials per timing [20]")
    p.add_argument("--repeats", type=int, default=3, help="timings of each setting, the median reported [3]")
    add_backend_arguments(p, default_workers=2)
    add_old_spelling(p, "--ray", "--backend ray", "backend", "store_const", const="ray")
    a = p.parse_args(argv)
    if "," in a.task:  # one task per command: the timings are the task's
        p.error(f"--task {a.task!r}: takes one task; run the command once per task")
    try:
        get_task(a.task)
        check_backend(a.backend, a.workers, a.address)
        if a.trials < 1 or a.repeats < 1 or not 2 <= a.workers <= (os.cpu_count() or 2) * 4:
            raise ConfigError(f"--trials {a.trials} and --repeats {a.repeats} must be >= 1, --workers {a.workers} >= 2")
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    configs = [("serial", 1, "local"), (f"local x{a.workers}", a.workers, "local")]
    if a.backend == "ray":
        configs.append((f"ray x{a.workers}", a.workers, "ray"))
    cold: dict[str, list[float]] = {c[0]: [] for c in configs}
    hot: dict[str, list[float]] = {c[0]: [] for c in configs}
    reference = None
    ceilings: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(a.repeats):
            for name, workers, backend in configs:
                for kind, store in (("whole", cold), ("warm", hot)):
                    if kind == "whole":
                        wall, outcomes = whole_command(a.task, a.policy, a.trials, workers, backend, Path(tmp) / f"{rep}.json",
                                                       a.address if backend == "ray" else None)
                    else:
                        wall, outcomes = warm(a.task, a.policy, a.trials, workers, backend, a.address if backend == "ray" else None)
                    reference = reference or outcomes
                    if outcomes != reference:
                        print(f"error: {name} ({kind}) gave other per-seed outcomes than the serial run:\n"
                              f"  serial: {reference}\n  {name}: {outcomes}", file=sys.stderr)
                        return 1
                    store[name].append(wall)
                    print(f"repeat {rep + 1}/{a.repeats} {name:>10} {kind:>5}: {wall:6.2f} s", file=sys.stderr)
            ceilings.append(cpu_ceiling(a.workers))
    n_ok = sum(o[1] for o in reference)
    print(f"{a.trials} {a.policy} trials of {a.task} ({n_ok}/{a.trials} successes, identical per-seed outcomes in every run); "
          f"median of {a.repeats} runs on {os.cpu_count()} CPU cores")
    print(f"{'':>12} {'whole command':>14} {'speed-up':>9} {'warm pool':>10} {'speed-up':>9}")
    base_c, base_h = statistics.median(cold["serial"]), statistics.median(hot["serial"])
    for name, *_ in configs:
        c, h = statistics.median(cold[name]), statistics.median(hot[name])
        print(f"{name:>12} {c:13.2f}s {base_c / c:8.2f}x {h:9.2f}s {base_h / h:8.2f}x")
    print(f"machine ceiling: {a.workers} processes of a CPU-bound loop ran {statistics.median(ceilings):.2f}x one process "
          f"(median of {len(ceilings)}, measured between the repeats; a pool cannot beat it)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
