"""The CLI: N seeded robot trials of one task and policy, a table, the success rate and its lower bound.

    python -m simassembly.run --task bread --trials 10 --policy oracle [--seed S] [--json PATH]
        [--resume] [--workers N] [--video DIR [--video-camera CAM] [--video-size WxH] [--video-fps F]]

Trial i uses seed S+i (shape ``test_seeds[(S+i) % n_test]``). With ``--json``
the results file is rewritten atomically after every trial, so an interrupted
(Ctrl-C) or killed run keeps what finished, and ``--resume`` runs only the seeds
the file lacks; it refuses a file written for another task, policy or config.
``--workers N`` runs trials in N spawned processes (each builds its own policy);
results are the same as a serial run and are reported in seed order.
``--video DIR`` writes ``DIR/<task>_<policy>_seed<S>.mp4`` per trial (see video.py).
Bad input exits with code 2 and names the valid choices; an interrupted run exits 130.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from .errors import ConfigError, SimAssemblyError, UnknownNameError
from .eval.results import format_table, load_results, summarize, task_file_digest, write_json_atomic
from .eval.runner import MAX_WORKERS, RunConfig, TrialJob, WorkerDiedError, execute_jobs
from .eval.trial import SPLITS, TrialResult
from .policies import POLICY_NAMES, make_policy
from .tasks import get_task, task_names

EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_FAILED = 2, 130, 1


# ----------------------------------------------------------------------------- argv -> config
def parse_args(argv: list[str] | None) -> RunConfig:
    from .sim.scene import CAMERAS

    p = argparse.ArgumentParser(prog="python -m simassembly.run", description="Robot assembly trials in MuJoCo.")
    p.add_argument("--task", required=True, help=f"one of: {', '.join(task_names())}")
    p.add_argument("--policy", default="oracle", help=f"one of: {', '.join(POLICY_NAMES)} [oracle]")
    p.add_argument("--trials", type=int, default=10, help="number of trials [10]")
    p.add_argument("--seed", type=int, default=0, help="base seed; trial i uses seed+i [0]")
    p.add_argument("--split", default="test", help=f"shape split, one of {', '.join(SPLITS)} [test]")
    p.add_argument("--pose-noise", default="30,20", help="noisy-oracle error MM,DEG [30,20]")
    p.add_argument("--checkpoint", default=None, help="learned policies: checkpoint file [policies/<policy>/<task>.pt]")
    p.add_argument("--json", default=None, help="write results here (rewritten atomically after each trial)")
    p.add_argument("--resume", action="store_true", help="continue the run in --json: only the seeds it lacks")
    p.add_argument("--workers", type=int, default=1, help=f"trials in N processes, 1..{MAX_WORKERS} [1]")
    p.add_argument("--video", default=None, metavar="DIR", help="write DIR/<task>_<policy>_seed<S>.mp4 per trial")
    p.add_argument("--video-camera", default="cam_left", help=f"scene camera, one of {', '.join(CAMERAS)} [cam_left]")
    p.add_argument("--video-size", default="320x240", help="WxH of each view [320x240]")
    p.add_argument("--video-fps", type=float, default=20.0, help="frames per simulated second [20]")
    p.add_argument("--no-video-wrist", dest="video_wrist", action="store_false", help="scene camera only, no wrist view")
    p.add_argument("--video-msaa", type=int, default=0, help="multisamples per pixel, 0..8 (4: smoother, ~2x slower) [0]")
    a = p.parse_args(argv)
    return RunConfig(task=a.task, policy=a.policy, trials=a.trials, seed=a.seed, split=a.split,
                     pose_noise=a.pose_noise, checkpoint=a.checkpoint, json=a.json, resume=a.resume, workers=a.workers, video=a.video,
                     video_camera=a.video_camera, video_size=a.video_size, video_fps=a.video_fps,
                     video_wrist=a.video_wrist, video_msaa=a.video_msaa)


def validate(cfg: RunConfig) -> None:
    """Every flag checked before anything runs or any file is written."""
    if cfg.trials < 1:
        raise ConfigError(f"--trials {cfg.trials}: must be >= 1")
    if cfg.seed < 0:
        raise ConfigError(f"--seed {cfg.seed}: must be >= 0")
    if cfg.split not in SPLITS:
        raise UnknownNameError("split", cfg.split, SPLITS)
    if not 1 <= cfg.workers <= MAX_WORKERS:
        raise ConfigError(f"--workers {cfg.workers}: must be an integer in 1..{MAX_WORKERS} "
                          f"(this machine has {os.cpu_count()} CPU cores)")
    if cfg.resume and not cfg.json:
        raise ConfigError("--resume needs --json PATH: the results file to continue")
    if cfg.json and Path(cfg.json).is_dir():
        raise ConfigError(f"--json {cfg.json}: is a folder; give a file path, e.g. {Path(cfg.json) / 'results.json'}")
    if cfg.video is not None:
        video_spec(cfg)


def video_spec(cfg: RunConfig):
    from .sim.scene import CAMERAS
    from .sim.video import VideoSpec, parse_video_size, validate_camera, validate_fps

    w, h = parse_video_size(cfg.video_size)
    validate_fps(cfg.video_fps)
    validate_camera(cfg.video_camera, CAMERAS)
    if not 0 <= cfg.video_msaa <= 8:
        raise ConfigError(f"--video-msaa {cfg.video_msaa}: must be in 0..8")
    if Path(cfg.video).exists() and not Path(cfg.video).is_dir():
        raise ConfigError(f"--video {cfg.video}: exists and is not a folder")
    return VideoSpec(directory=cfg.video, camera=cfg.video_camera, width=w, height=h, fps=cfg.video_fps,
                     wrist=cfg.video_wrist, msaa=cfg.video_msaa)


# ----------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    cfg = parse_args(argv)
    try:
        validate(cfg)
        task = get_task(cfg.task)
        make_policy(cfg.policy, pose_noise=cfg.pose_noise, task=cfg.task, checkpoint=cfg.checkpoint)  # fails before any trial
        vspec = video_spec(cfg) if cfg.video else None
        sha = task_file_digest(task)
        done = load_results(Path(cfg.json), cfg, sha) if cfg.resume else []
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    from tqdm import tqdm

    if cfg.json and not cfg.resume and Path(cfg.json).exists():
        print(f"note: overwriting {cfg.json} (use --resume to continue it)", file=sys.stderr)
    have = {r.seed for r in done}
    jobs = [TrialJob(task, cfg.policy, s, cfg.split, cfg.pose_noise, vspec, cfg.checkpoint)
            for s in range(cfg.seed, cfg.seed + cfg.trials) if s not in have]
    if cfg.resume:
        print(f"resuming {cfg.json}: {len(done)} of {cfg.trials} trials done, {len(jobs)} to run", file=sys.stderr)
    results: list[TrialResult] = list(done)
    t0 = time.perf_counter()
    bar = tqdm(total=cfg.trials, initial=len(done), desc=f"{cfg.task}/{cfg.policy}", unit="trial", file=sys.stderr)

    def record(job: TrialJob, r: TrialResult) -> None:
        results.append(r)
        bar.update(1)
        bar.set_postfix_str(f"{sum(x.success for x in results)}/{len(results)} ok")
        if cfg.json:
            write_json_atomic(Path(cfg.json), summarize(cfg, results, sha))

    if cfg.json and not jobs:
        write_json_atomic(Path(cfg.json), summarize(cfg, results, sha))
    try:
        execute_jobs(jobs, cfg.workers, record)
    except OSError as exc:  # e.g. the results file's folder is not writable
        bar.close()
        print(f"\nerror: cannot write results: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except (KeyboardInterrupt, WorkerDiedError) as exc:
        bar.close()
        kept = f" and kept in {cfg.json}; continue with the same command plus --resume" if cfg.json else " (no --json: not kept)"
        why = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"error: {exc}"
        print(f"\n{why}: {len(results)} of {cfg.trials} trials finished{kept}", file=sys.stderr)
        return EXIT_INTERRUPTED if isinstance(exc, KeyboardInterrupt) else EXIT_FAILED
    bar.close()
    results.sort(key=lambda r: r.seed)
    s = summarize(cfg, results, sha)
    print(format_table(results))
    print(f"\n{cfg.task} / {cfg.policy}: {s['successes']}/{s['n_trials']} successes "
          f"({100 * s['success_rate']:.0f}%), 95% lower bound {100 * s['success_lower_bound_95']:.0f}% "
          f"[{time.perf_counter() - t0:.0f} s{f', {cfg.workers} workers' if cfg.workers > 1 else ''}]")
    if vspec is not None:
        ran = [r for r in results if "video" in r.timings]
        if ran:
            per = sum(r.timings["video"] for r in ran) / len(ran)
            print(f"videos: {len(ran)} in {vspec.directory}, rendering {per:.1f} s per trial")
    if any(not math.isfinite(r.t_err_mm) for r in results):
        print("warning: some final errors are not finite", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
