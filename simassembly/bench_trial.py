"""Benchmark: per-phase wall time of oracle trials and the control loop's real-time factor.

    python -m simassembly.bench_trial --task bread --trials 10

Prints the median of each phase (build, scan, predict, plan, simulate, check)
over the trials (``--policy``: oracle by default, which reads the true poses and
does not scan; a camera policy's scan is its ``scan`` phase), the median time
of one three-camera scan of each trial's scene (``camera scan``: the first scan
of a new scene, render context included, and a repeat scan of the same scene), the real-time factor of the control loop (simulated seconds per
wall second of the simulate phase, no rendering), the raw mj_step cost of the
scene, and the total wall time of the trials.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import mujoco

from .eval.trial import run_trial
from .policies import make_policy
from .tasks import get_task


def time_scans(task, seeds) -> tuple[list[float], list[float]]:
    """Wall time [s] of ``scan_clouds`` on each seed's trial scene at its initial pose (the trial's scan rng):
    the first scan of the new scene, then a second scan of the same scene."""
    from .eval.trial import setup_trial
    from .seeding import scan_rng
    from .sim.perception import scan_clouds

    first, repeat = [], []
    for seed in seeds:
        scene = setup_trial(task, seed).scene
        for out in (first, repeat):
            t = time.perf_counter()
            scan_clouds(scene, rng=scan_rng(seed))
            out.append(time.perf_counter() - t)
    return first, repeat


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m simassembly.bench_trial")
    p.add_argument("--task", default="bread")
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", default="oracle", help="policy of the trials (default oracle: no camera scan)")
    p.add_argument("--no-scan", action="store_true", help="skip the separate camera-scan timing")
    p.add_argument("--workers", type=int, default=0, help="also time the trials with this many worker processes")
    a = p.parse_args(argv)
    task = get_task(a.task)
    policy = make_policy(a.policy, task=a.task)
    t0 = time.perf_counter()
    results = [run_trial(task, policy, a.seed + i) for i in range(a.trials)]
    total = time.perf_counter() - t0
    phases = ["build", "scan", "predict", "plan", "simulate", "check"]
    print(f"task {a.task}, {a.trials} {a.policy} trials, {sum(r.success for r in results)} successes")
    print("| phase | median [s] | max [s] |\n|---|---|---|")
    for ph in phases:
        xs = [r.timings[ph] for r in results if ph in r.timings]
        if xs:
            print(f"| {ph} | {statistics.median(xs):.3f} | {max(xs):.3f} |")
    if not a.no_scan:
        first, repeat = time_scans(task, range(a.seed, a.seed + a.trials))
        print(f"| camera scan (new scene) | {statistics.median(first):.3f} | {max(first):.3f} |")
        print(f"| camera scan (same scene again) | {statistics.median(repeat):.3f} | {max(repeat):.3f} |")
    rtf = [r.sim_time / r.timings["simulate"] for r in results if r.timings.get("simulate")]
    if rtf:
        print(f"control-loop real-time factor: median {statistics.median(rtf):.1f}x (min {min(rtf):.1f}x, max {max(rtf):.1f}x)")
    # raw physics cost of the same scene
    from .seeding import trial_rng
    from .sim.scene import build_scene

    pair = task.make_pair(task.test_seeds[0])
    scene = build_scene(task, pair, trial_rng(0))
    n = 2000
    ts = []
    for _ in range(3):
        t = time.perf_counter()
        mujoco.mj_step(scene.model, scene.data, nstep=n)
        ts.append((time.perf_counter() - t) / n)
    step = statistics.median(ts)
    print(f"raw mj_step: {step * 1e6:.1f} us/step -> {scene.model.opt.timestep / step:.0f}x real time")
    print(f"total wall time of {a.trials} trials: {total:.1f} s")
    if a.workers > 1:
        from .eval.runner import TrialJob, execute_jobs

        jobs = [TrialJob(task, a.policy, a.seed + i) for i in range(a.trials)]
        t = time.perf_counter()
        execute_jobs(jobs, a.workers, lambda job, r: None)
        par = time.perf_counter() - t
        print(f"with --workers {a.workers}: {par:.1f} s (speed-up {total / par:.2f}x over the serial run above, "
              f"process start-up included)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
