"""Benchmark: per-phase wall time of oracle trials and the control loop's real-time factor.

    python -m simassembly.bench_trial --task bread --trials 10
    python -m simassembly.bench_trial --task plug --trials 10 --policy twobytwo --baseline

Prints the median of each phase (build, scan, predict, refine, plan, simulate, check)
over the trials (``--policy``: oracle by default, which reads the true poses and
does not scan; a camera policy's scan is its ``scan`` phase), the median time
of one three-camera scan of each trial's scene (``camera scan``: the first scan
of a new scene, render context included, and a repeat scan of the same scene;
``--baseline`` also times, interleaved on the same scenes, the scan as it was
before the shared offscreen context, :func:`reference_scan`, and checks that
both give the same clouds), the real-time factor of the control loop (simulated
seconds per wall second of the simulate phase, no rendering), the raw mj_step
cost of the scene, and the total wall time of the trials.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import mujoco

from .errors import ConfigError, SimAssemblyError
from .eval.trial import run_trial
from .policies import make_policy
from .tasks import get_task


def reference_scan(scene, config=None, rng=None):
    """The scan as it was before the shared offscreen context (docs/guides/sensors.md, "Rendering the scan"): a new
    ``mujoco.Renderer`` for the scene's model, depth and then segmentation in two passes per camera, then
    perception's own back-projection, outlier filter and resampling (ideal sensor). The baseline of
    ``--baseline`` and the reference the tests compare the scan with."""
    import numpy as np

    from .pointclouds import farthest_point_sample
    from .sim.perception import CameraConfig, backproject, camera_intrinsics, remove_outliers

    cfg = config or CameraConfig()
    rng = rng if rng is not None else np.random.default_rng(0)
    renderer = mujoco.Renderer(scene.model, cfg.height, cfg.width)
    points: tuple[list, list] = ([], [])
    try:
        for cam in [scene.model.camera(name).id for name in cfg.cameras]:
            renderer.update_scene(scene.data, camera=cam)
            renderer.enable_depth_rendering()
            depth = renderer.render().astype(np.float64)
            renderer.disable_depth_rendering()
            renderer.enable_segmentation_rendering()
            seg = renderer.render()
            renderer.disable_segmentation_rendering()
            is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
            f, cx, cy = camera_intrinsics(scene.model, cam, cfg.width, cfg.height)
            pos, mat = scene.data.cam_xpos[cam].copy(), scene.data.cam_xmat[cam].reshape(3, 3).copy()
            for geoms, out in zip((scene.a_geoms, scene.b_geoms), points, strict=True):
                mask = is_geom & np.isin(seg[..., 0], geoms)
                if mask.any():
                    out.append(backproject(depth, mask, f, cx, cy, pos, mat))
    finally:
        renderer.close()
    clean = [remove_outliers(np.concatenate(p), cfg.outlier_k, cfg.outlier_std) for p in points]
    return farthest_point_sample(clean[0], cfg.n_points, rng), farthest_point_sample(clean[1], cfg.n_points, rng)


def time_scans(task, seeds, baseline: bool = False) -> dict[str, list[float]]:
    """Wall time [s] of ``scan_clouds`` on each seed's trial scene at its initial pose (the trial's scan rng):
    the first scan of the new scene, then a second scan of the same scene; with ``baseline``, first the
    :func:`reference_scan` of the same scene, and whether its clouds equal the scan's (1.0) or not (0.0)."""
    import numpy as np

    from .eval.trial import setup_trial
    from .seeding import scan_rng
    from .sim.perception import scan_clouds

    out: dict[str, list[float]] = {"new scene": [], "same scene again": []}
    if baseline:
        out.update({"before: new scene": [], "identical": []})
    for seed in seeds:
        scene = setup_trial(task, seed).scene
        if baseline:
            t = time.perf_counter()
            ref = reference_scan(scene, rng=scan_rng(seed))
            out["before: new scene"].append(time.perf_counter() - t)
        for key in ("new scene", "same scene again"):
            t = time.perf_counter()
            clouds = scan_clouds(scene, rng=scan_rng(seed))
            out[key].append(time.perf_counter() - t)
        if baseline:
            out["identical"].append(float(all(np.array_equal(a, b) for a, b in zip(clouds, ref, strict=True))))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m simassembly.bench_trial")
    p.add_argument("--task", default="bread", help="the task (one) [bread]")
    p.add_argument("--trials", type=int, default=10, help="trials timed [10]")
    p.add_argument("--seed", type=int, default=0, help="the first trial's seed [0]")
    p.add_argument("--policy", default="oracle", help="policy of the trials (default oracle: no camera scan)")
    p.add_argument("--no-scan", action="store_true", help="skip the separate camera-scan timing")
    p.add_argument("--baseline", action="store_true",
                   help="also time the scan as before the shared offscreen context (a new mujoco.Renderer per "
                        "model, two passes per camera), interleaved on the same scenes, and compare the clouds")
    p.add_argument("--workers", type=int, default=0, help="also time the trials with this many worker processes")
    a = p.parse_args(argv)
    if "," in a.task:  # one task per command: the timings are the task's
        p.error(f"--task {a.task!r}: takes one task; run the command once per task")
    try:  # every flag checked before the first trial
        if a.trials < 1 or a.seed < 0 or a.workers < 0:
            raise ConfigError(f"--trials {a.trials} / --seed {a.seed} / --workers {a.workers}: need >= 1 trial from a seed "
                              ">= 0, and >= 0 workers")
        task = get_task(a.task)
        policy = make_policy(a.policy, task=task.name)
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    results = [run_trial(task, policy, a.seed + i) for i in range(a.trials)]
    total = time.perf_counter() - t0
    phases = ["build", "scan", "predict", "refine", "plan", "simulate", "check"]
    print(f"task {a.task}, {a.trials} {a.policy} trials, {sum(r.success for r in results)} successes")
    print("| phase | median [s] | max [s] |\n|---|---|---|")
    for ph in phases:
        xs = [r.timings[ph] for r in results if ph in r.timings]
        if xs:
            print(f"| {ph} | {statistics.median(xs):.3f} | {max(xs):.3f} |")
    if not a.no_scan:
        scans = time_scans(task, range(a.seed, a.seed + a.trials), a.baseline)
        identical = scans.pop("identical", None)
        for key, xs in scans.items():
            print(f"| camera scan ({key}) | {statistics.median(xs):.3f} | {max(xs):.3f} |")
        if identical is not None:
            print(f"clouds identical to the baseline's: {int(sum(identical))}/{len(identical)} scenes")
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
        from .eval.spec import RunSpec

        jobs = [TrialJob(task, RunSpec(task=task.name, policy=a.policy), a.seed + i) for i in range(a.trials)]
        t = time.perf_counter()
        execute_jobs(jobs, a.workers, lambda job, r: None)
        par = time.perf_counter() - t
        print(f"with --workers {a.workers}: {par:.1f} s (speed-up {total / par:.2f}x over the serial run above, "
              f"process start-up included)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
