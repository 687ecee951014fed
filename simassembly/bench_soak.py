"""Soak test: many learned trials in one process; memory and file handles must stay flat.

    python -m simassembly.bench_soak [--trials 1000] [--policy twobytwo] [--task cup,flower,bread,plug]
        [--every 50] [--out PATH]

Trials run in this process (the one a serial run uses, and the one a pool's workers resemble),
the tasks taken in turn and seed i for trial i, so every trial builds a new scene, a new MuJoCo
model and a new render target. Every ``--every`` trials it samples the resident set size (VmRSS),
the open file descriptors, the renderers perception keeps and the MjrContexts built so far. It prints the samples and the growth of
RSS from trial 100 (after warm-up: caches filled, networks loaded) to the last trial; ``--out``
keeps the samples (a CSV file). Exit 1 when RSS grew 10% or more, or file descriptors grew.
"""

from __future__ import annotations

import argparse
import csv
import gc
import os
import sys
import time
from pathlib import Path

from .cli import add_out_argument, add_task_argument, tasks_of
from .errors import ConfigError, SimAssemblyError
from .eval.runner import LocalPool, TrialJob
from .eval.spec import RunSpec
from .outputs import check_output_file, replace_atomically
from .tasks import get_task

WARM_TRIAL = 100  # RSS growth is measured from here: after every task's caches and networks are loaded
MAX_RSS_GROWTH = 0.10


def rss_mb() -> float:
    """This process's resident set size [MiB], from /proc (Linux)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise OSError("no VmRSS in /proc/self/status")


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def live_renderers() -> int:
    """Renderers the perception module keeps now (a bounded cache: one per recent model)."""
    from .sim import perception

    return len(perception._RENDERERS)


def mjr_contexts_built() -> int:
    """MjrContexts made so far in this process (each new one frees the one before: there is one at a time)."""
    from .sim.offscreen import CONTEXT

    return CONTEXT.builds


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m simassembly.bench_soak", description=__doc__.split("\n")[0])
    p.add_argument("--trials", type=int, default=1000, help="trials in the one process [1000]")
    p.add_argument("--policy", default="twobytwo", help="policy of the trials [twobytwo]")
    add_task_argument(p, "tasks, taken in turn", default=("cup", "flower", "bread", "plug"))
    p.add_argument("--every", type=int, default=50, help="sample every N trials [50]")
    add_out_argument(p, "write the samples to this CSV file", old=("--csv",), type=Path, default=None)
    a = p.parse_args(argv)
    try:
        specs = [get_task(t) for t in tasks_of(a)]
        out = check_output_file(a.out, "--out") if a.out is not None else None  # before the first trial
        if a.trials <= WARM_TRIAL or a.every < 1:
            raise ConfigError(f"--trials {a.trials} must be > {WARM_TRIAL} (the warm-up), --every {a.every} >= 1")
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    samples: list[dict] = []
    outcomes = {"success": 0, "failure": 0}
    t0 = time.perf_counter()

    def sample(n: int) -> None:
        gc.collect()
        s = {"trial": n, "rss_mb": round(rss_mb(), 1), "open_fds": open_fds(), "renderers": live_renderers(), "mjr_built": mjr_contexts_built(),
             "elapsed_s": round(time.perf_counter() - t0, 1), **outcomes}
        samples.append(s)
        print(" ".join(f"{k}={v}" for k, v in s.items()), flush=True)

    def record(job: TrialJob, r) -> None:
        outcomes["success" if r.success else "failure"] += 1
        n = sum(outcomes.values())
        if n % a.every == 0 or n in (1, WARM_TRIAL, a.trials):
            sample(n)

    jobs = (TrialJob(specs[i % len(specs)], RunSpec(task=specs[i % len(specs)].name, policy=a.policy), i) for i in range(a.trials))
    with LocalPool(1) as pool:
        pool.run(jobs, record)
    if out is not None:
        def write(f) -> None:
            w = csv.DictWriter(f, fieldnames=list(samples[0]))
            w.writeheader()
            w.writerows(samples)

        replace_atomically(out, write)
    at = {s["trial"]: s for s in samples}
    warm, last = at[WARM_TRIAL], samples[-1]
    growth = last["rss_mb"] / warm["rss_mb"] - 1
    print(f"\n{a.trials} {a.policy} trials ({outcomes['success']} successes) in {last['elapsed_s']:.0f} s: "
          f"RSS {warm['rss_mb']:.0f} MiB at trial {WARM_TRIAL}, {last['rss_mb']:.0f} MiB at trial {last['trial']} "
          f"({100 * growth:+.1f}%); open files {warm['open_fds']} -> {last['open_fds']}; "
          f"renderers kept {warm['renderers']} -> {last['renderers']}")
    ok = growth < MAX_RSS_GROWTH and last["open_fds"] <= warm["open_fds"]
    print("soak: " + ("flat" if ok else "GREW"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
