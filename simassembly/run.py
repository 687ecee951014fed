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
import hashlib
import json
import math
import os
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import MISSING, asdict, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import ConfigError, SimAssemblyError, UnknownNameError
from .policies import POLICY_NAMES, make_policy
from .tasks import TaskSpec, get_task, task_names
from .trial import SPLITS, TrialResult, failed_result, run_trial

if TYPE_CHECKING:
    from .policies import Policy
    from .video import VideoSpec

MAX_WORKERS = 64
EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_FAILED = 2, 130, 1
# Keys of the results file's "config" that must match for --resume (the rest: how, not what, was run).
RESUME_KEYS = ("task", "policy", "seed", "split", "pose_noise")


@dataclass(frozen=True)
class RunConfig:
    task: str
    policy: str = "oracle"
    trials: int = 10
    seed: int = 0
    split: str = "test"
    pose_noise: str = "30,20"
    checkpoint: str | None = None
    json: str | None = None
    resume: bool = False
    workers: int = 1
    video: str | None = None  # folder for one mp4 per trial
    video_camera: str = "cam_left"
    video_size: str = "320x240"  # of each view [px]
    video_fps: float = 20.0
    video_wrist: bool = True
    video_msaa: int = 0  # offscreen multisamples; 4 looks smoother and renders ~2x slower on Mesa


class WorkerDiedError(SimAssemblyError):
    """A worker process ended without returning its trials (crash, OOM kill)."""


def success_lower_bound(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson lower bound on the success probability after k of n."""
    if n == 0 or k == 0:
        return 0.0
    from scipy.stats import beta

    return float(beta.ppf(1.0 - confidence, k, n - k + 1))


def write_json_atomic(path: Path, payload: dict) -> None:
    """Write to a temp file beside ``path``, fsync, then rename over it: readers see old or new, never half."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        umask = os.umask(0)
        os.umask(umask)
        with os.fdopen(fd, "w") as f:
            os.fchmod(f.fileno(), 0o666 & ~umask)  # mkstemp's 0600 would hide results from other users
            json.dump(payload, f, indent=1)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def task_file_digest(task: TaskSpec) -> str | None:
    """sha256 of the task file, so --resume notices a task that changed under it."""
    try:
        return hashlib.sha256(Path(task.path).read_bytes()).hexdigest() if task.path else None
    except OSError:
        return None


def summarize(cfg: RunConfig, results: list[TrialResult], task_sha256: str | None = None) -> dict:
    results = sorted(results, key=lambda r: r.seed)
    k = sum(r.success for r in results)
    n = len(results)
    return {
        "task": cfg.task, "policy": cfg.policy, "seed": cfg.seed, "split": cfg.split,
        "success_rate": k / n if n else 0.0, "successes": k, "n_trials": n,
        "success_lower_bound_95": success_lower_bound(k, n), "config": asdict(cfg),
        "task_file_sha256": task_sha256,
        "trials": [r.to_json() for r in results],
    }


def format_table(results: list[TrialResult]) -> str:
    head = f"{'trial':>5} {'seed':>5} {'shape':>6} {'outcome':<8} {'failure':<22} {'t_err[mm]':>9} {'r_err[deg]':>10} {'time[s]':>7}"
    lines = [head, "-" * len(head)]
    for i, r in enumerate(results):
        total = sum(r.timings.values())
        lines.append(f"{i:>5} {r.seed:>5} {r.shape_seed:>6} {'success' if r.success else 'FAIL':<8} "
                     f"{(r.failure or '-'):<22} {r.t_err_mm:>9.1f} {r.r_err_deg:>10.1f} {total:>7.1f}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- trials (serial or in workers)
@dataclass(frozen=True)
class TrialJob:
    """Everything a (possibly spawned) process needs to run one trial; picklable."""

    task: str
    policy: str
    seed: int
    split: str = "test"
    pose_noise: str = "30,20"
    video: VideoSpec | None = None
    checkpoint: str | None = None


PolicyKey = tuple[str, str, str, str | None]  # policy, pose noise, task (learned policies load per task), checkpoint
_WORKER_POLICIES: dict[PolicyKey, Policy] = {}  # a worker process builds each policy once


def run_job(job: TrialJob, policies: dict[PolicyKey, Policy], on_tick: Callable | None = None) -> TrialResult:
    """One trial, its policy from ``policies`` (built by make_policy on first use); a bug inside the
    trial becomes an ``internal_error`` result so the other trials go on."""
    task = get_task(job.task)
    key = (job.policy, job.pose_noise, job.task, job.checkpoint)
    if key not in policies:
        policies[key] = make_policy(job.policy, pose_noise=job.pose_noise, task=job.task, checkpoint=job.checkpoint)
    policy = policies[key]
    video = None
    if job.video is not None:
        from .video import TrialVideo

        video = TrialVideo(job.video, job.task, job.policy, job.seed)
    ticks = [f for f in (video.on_tick if video else None, on_tick) if f is not None]
    tick = ticks[0] if len(ticks) == 1 else (lambda scene: [f(scene) for f in ticks]) if ticks else None
    try:
        r = run_trial(task, policy, job.seed, split=job.split, on_tick=tick)
    except KeyboardInterrupt:
        if video:
            video.close()
        raise
    except Exception as exc:
        traceback.print_exc(file=sys.stderr)
        r = failed_result(task, policy, job.seed, job.split, "internal_error", f"{type(exc).__name__}: {exc}")
    if video is not None:
        _finish_video(video, job, task, r)
    return r


def _finish_video(video, job: TrialJob, task: TaskSpec, r: TrialResult) -> None:
    render_in_loop = video.render_time  # spent inside the simulate phase
    scene = None
    try:
        if video.n_frames == 0:  # ended before the first tick (e.g. unreachable): a still of the start
            from .scene import build_trial_scene
            from .trial import trial_rng, trial_shape_seed

            scene = build_trial_scene(task, trial_shape_seed(task, job.seed, job.split), trial_rng(job.seed))
        video.finish(r.success, r.failure, r.detail, scene=scene)
    except Exception as exc:  # a broken video must not lose the trial
        video.close()
        print(f"warning: video for seed {job.seed} failed: {type(exc).__name__}: {exc}", file=sys.stderr)
    if "simulate" in r.timings:
        r.timings["simulate"] -= render_in_loop
    r.timings["video"] = video.render_time


def _worker_init() -> None:
    # Ctrl-C reaches the whole process group: the parent handles it and ends the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker_run(job: TrialJob) -> TrialResult:
    return run_job(job, _WORKER_POLICIES)


def _terminate(pool) -> None:
    terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
    if terminate is not None:
        terminate()
        return
    for p in list(getattr(pool, "_processes", {}).values()):
        if p.is_alive():
            p.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def execute_jobs(jobs: Sequence[TrialJob], workers: int, on_result: Callable[[TrialJob, TrialResult], None]) -> None:
    """Run ``jobs`` serially (workers 1) or in ``workers`` spawned processes; ``on_result`` in the parent as each ends.

    Raises KeyboardInterrupt (workers ended) or :class:`WorkerDiedError`; results already passed to
    ``on_result`` are the caller's to keep.
    """
    if any(j.video is not None for j in jobs):
        from .video import ensure_gl_backend

        ensure_gl_backend()
    if workers <= 1 or len(jobs) <= 1:
        policies: dict[PolicyKey, Policy] = {}
        for job in jobs:
            on_result(job, run_job(job, policies))
        return
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=mp.get_context("spawn"),
                               initializer=_worker_init)
    try:
        pending = {pool.submit(_worker_run, j): j for j in jobs}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                job = pending.pop(fut)
                try:
                    r = fut.result()
                except BrokenProcessPool as exc:
                    lost = sorted(j.seed for j in [job, *pending.values()])
                    raise WorkerDiedError(f"a worker process died ({exc}); trials of seeds {lost} did not finish") from None
                on_result(job, r)
    except BaseException:
        _terminate(pool)
        raise
    pool.shutdown(wait=True)


# ----------------------------------------------------------------------------- argv -> config
def parse_args(argv: list[str] | None) -> RunConfig:
    from .scene import CAMERAS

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
    from .scene import CAMERAS
    from .video import VideoSpec, parse_video_size, validate_camera, validate_fps

    w, h = parse_video_size(cfg.video_size)
    validate_fps(cfg.video_fps)
    validate_camera(cfg.video_camera, CAMERAS)
    if not 0 <= cfg.video_msaa <= 8:
        raise ConfigError(f"--video-msaa {cfg.video_msaa}: must be in 0..8")
    if Path(cfg.video).exists() and not Path(cfg.video).is_dir():
        raise ConfigError(f"--video {cfg.video}: exists and is not a folder")
    return VideoSpec(directory=cfg.video, camera=cfg.video_camera, width=w, height=h, fps=cfg.video_fps,
                     wrist=cfg.video_wrist, msaa=cfg.video_msaa)


# ----------------------------------------------------------------------------- resume
_TRIAL_FIELDS = {f.name for f in fields(TrialResult)}
_REQUIRED_TRIAL_FIELDS = {f.name for f in fields(TrialResult) if f.default is MISSING and f.default_factory is MISSING}


def load_results(path: Path, cfg: RunConfig, task_sha256: str | None) -> list[TrialResult]:
    """The finished trials of a results file that ``cfg`` may continue; ConfigError names what does not fit."""
    if not path.is_file():
        raise ConfigError(f"--resume: results file {str(path)!r} does not exist; run without --resume to start it")
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"--resume: results file {str(path)!r} is not readable JSON ({exc}); "
                          "move it away or run without --resume to start over") from None
    if not isinstance(raw, dict) or not isinstance(raw.get("config"), dict) or not isinstance(raw.get("trials"), list):
        raise ConfigError(f"--resume: {str(path)!r} is not a simassembly results file "
                          "(expected an object with 'config' and 'trials')")
    old, new = raw["config"], asdict(cfg)
    diff = [f"{k}: {old.get(k)!r} in the file, {new[k]!r} now" for k in RESUME_KEYS if old.get(k) != new[k]]
    if diff:
        raise ConfigError(f"--resume: {str(path)!r} belongs to another run ({'; '.join(diff)}); "
                          "use the file's settings or another --json path")
    old_sha = raw.get("task_file_sha256")
    if old_sha and task_sha256 and old_sha != task_sha256:
        raise ConfigError(f"--resume: task file of {cfg.task!r} changed since {str(path)!r} was written; "
                          "its trials would not be comparable: start a new --json file")
    want = set(range(cfg.seed, cfg.seed + cfg.trials))
    results: dict[int, TrialResult] = {}
    for i, t in enumerate(raw["trials"]):
        if not isinstance(t, dict) or not _REQUIRED_TRIAL_FIELDS <= set(t) or not isinstance(t.get("seed"), int):
            missing = sorted(_REQUIRED_TRIAL_FIELDS - set(t)) if isinstance(t, dict) else ["(not an object)"]
            raise ConfigError(f"--resume: {str(path)!r}: trials[{i}] is malformed (missing {', '.join(missing) or 'an int seed'})")
        if t["seed"] in results:
            raise ConfigError(f"--resume: {str(path)!r}: seed {t['seed']} appears twice")
        if t["seed"] not in want:
            raise ConfigError(f"--resume: {str(path)!r} holds seed {t['seed']}, outside this run's seeds "
                              f"{cfg.seed}..{cfg.seed + cfg.trials - 1}; use --trials >= {t['seed'] - cfg.seed + 1}")
        results[t["seed"]] = TrialResult(**{k: v for k, v in t.items() if k in _TRIAL_FIELDS})
    return list(results.values())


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
    jobs = [TrialJob(cfg.task, cfg.policy, s, cfg.split, cfg.pose_noise, vspec, cfg.checkpoint)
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
