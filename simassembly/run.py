"""The CLI: N seeded robot trials of one task and policy, a table, the success rate and its lower bound.

    python -m simassembly.run --task bread|PATH.toml | --pairs DIR  --trials 10 [--policy SPEC [--policy-opt KEY=VALUE ...]]
        [--seed S] [--json PATH] [--resume] [--workers N] [--backend local|ray [--address HOST:PORT]]
        [--on-policy-error stop|continue] [--sensor NAME [--sensor-noise-scale K]] [--outline-refinement on|off]
        [--video DIR [--video-camera CAM] [--video-size WxH] [--video-fps F]] [--report DIR]

``--policy`` defaults to ``twobytwo``, the paper's network; ``oracle`` (the true poses) measures the
pipeline's own ceiling. ``--sensor`` defaults to ``realistic``, a RealSense D415-class depth camera
(``sim/sensor.py``); ``ideal`` is the exact render. A spec may also name an installed plugin, ``package.module:Factory`` or
``remote://HOST:PORT`` (``python -m simassembly.serve``); ``--checkpoint PATH`` and ``--pose-noise MM,DEG``
are shorthands for ``--policy-opt checkpoint=PATH`` and ``--policy-opt pose_noise=MM,DEG``. A trial the
policy fails (it raised, returned a non-rigid pose, its server went away) is a ``policy_error``:
excluded from the success rate; ``--on-policy-error stop`` (the default) then ends the run (exit 1,
finished trials kept, ``--resume`` runs the rest), ``continue`` goes on.

Trial i uses seed S+i (shape ``test_seeds[(S+i) % n_test]``). With ``--json``
the results file is rewritten atomically after every trial, so an interrupted
(Ctrl-C) or killed run keeps what finished, and ``--resume`` runs only the seeds
the file lacks; it refuses a file written for another task, policy or config.
``--workers N`` runs trials in N processes (this one and N-1 spawned workers, each building its
own policy); ``--backend ray`` runs them on N Ray actors instead (default: every CPU of the
cluster), on a local Ray instance or, with ``--address``, on a running cluster. Results are the
same as a serial run and are reported in seed order.
``--video DIR`` writes ``DIR/<task>_<policy>_seed<S>.mp4`` per trial (see video.py).
``--report DIR`` writes an HTML page ``DIR/index.html`` of the run (summary, chart, every trial with its
video; ``eval/report.py``), also of the trials an interrupted run finished.
Bad input exits with code 2 and names the valid choices; an interrupted run exits 130.
"""

from __future__ import annotations

import argparse
import math
import shlex
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

from .errors import ConfigError, InfrastructureError, SimAssemblyError, UnknownNameError
from .eval.backends import add_backend_arguments, check_backend, open_pool
from .eval.report import check_report_dir, write_report
from .eval.results import INFRASTRUCTURE_FAILURES, counted, format_table, load_results, summarize, task_file_digest, write_json_atomic
from .eval.runner import ON_POLICY_ERROR, RunConfig, TrialJob, TrialPool, WorkerDiedError, execute_jobs
from .eval.trial import SPLITS, TrialResult, trial_shape_seed
from .outputs import ResultsLock, check_output_file
from .policies import make_policy, parse_policy_options, policy_choices
from .sim.renderer import check_gl_env, check_renderer
from .sim.sensor import SensorModel, get_sensor, sensor_names
from .sim.video import check_video_dir
from .tasks import get_task, task_choices
from .tasks.loader import pairs_task
from .tasks.outline import task_outline

EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_FAILED = 2, 130, 1
PAIRS_PREFIX = "pairs:"  # RunConfig.task of a --pairs run until the folder is read


class PolicyStopped(SimAssemblyError):
    """A trial ended in ``policy_error`` and the run was asked to stop on it."""


# ----------------------------------------------------------------------------- argv -> config
def parse_args(argv: list[str] | None) -> tuple[RunConfig, dict, str | None]:
    """argv -> the run's config, the video settings (validated by :func:`validate`) and the --report folder."""
    from .sim.scene import CAMERAS

    p = argparse.ArgumentParser(prog="python -m simassembly.run", description="Robot assembly trials in MuJoCo.")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--task", help=f"one of: {task_choices()}; or PATH.toml, a task file anywhere")
    which.add_argument("--pairs", metavar="DIR", help="a folder of mesh pair folders instead of a task: trial seed s uses "
                       "the pair folder test[s %% n] of the folders in sorted order (docs/guides/own_objects.md, \"Mesh pairs\")")
    p.add_argument("--policy", default="twobytwo",
                   help=f"one of: {', '.join(policy_choices())}; or package.module:Factory, or remote://HOST:PORT [twobytwo]")
    p.add_argument("--policy-opt", action="append", default=[], metavar="KEY=VALUE", help="a policy option (repeatable)")
    p.add_argument("--trials", type=int, default=10, help="number of trials [10]")
    p.add_argument("--seed", type=int, default=0, help="base seed; trial i uses seed+i [0]")
    p.add_argument("--split", default="test", help=f"shape split, one of {', '.join(SPLITS)} [test]")
    p.add_argument("--sensor", default="realistic",
                   help=f"the depth cameras' model, one of {', '.join(sensor_names())} [realistic]")
    p.add_argument("--sensor-noise-scale", type=float, default=1.0, metavar="K",
                   help="factor on every noise magnitude of --sensor, >= 0; 0 is the ideal sensor [1]")
    p.add_argument("--outline-refinement", default="on", choices=("on", "off"), help="turn A's estimate onto the sides of its outline seen from "
                   "above, where the task's family promises one (docs/design.md, \"Estimate refinement\"); off: plan "
                   "with the policy's estimate as given. One of on, off [on]")
    p.add_argument("--pose-noise", default=None, help="noisy-oracle error MM,DEG (= --policy-opt pose_noise=MM,DEG) [30,20]")
    p.add_argument("--checkpoint", default=None, help="learned policies: checkpoint file (= --policy-opt checkpoint=PATH) "
                   "[policies/<policy>/<task>.pt]")
    p.add_argument("--json", default=None, help="write results here (rewritten atomically after each trial)")
    p.add_argument("--resume", action="store_true", help="continue the run in --json: only the seeds it lacks")
    add_backend_arguments(p, default_workers=None)
    p.add_argument("--on-policy-error", default="stop", help=f"one of {', '.join(ON_POLICY_ERROR)} [stop]")
    p.add_argument("--video", default=None, metavar="DIR", help="write DIR/<task>_<policy>_seed<S>.mp4 per trial")
    p.add_argument("--video-camera", default="cam_left", help=f"scene camera, one of {', '.join(CAMERAS)} [cam_left]")
    p.add_argument("--video-size", default="320x240", help="WxH of each view [320x240]")
    p.add_argument("--video-fps", type=float, default=20.0, help="frames per simulated second [20]")
    p.add_argument("--report", default=None, metavar="DIR", help="write an HTML report DIR/index.html of the run")
    p.add_argument("--no-video-wrist", dest="video_wrist", action="store_false", help="scene camera only, no wrist view")
    p.add_argument("--video-msaa", type=int, default=0, help="multisamples per pixel, 0..8 (4: smoother, ~2x slower) [0]")
    a = p.parse_args(argv)
    opts = list(a.policy_opt)
    for key, value in (("pose_noise", a.pose_noise), ("checkpoint", a.checkpoint)):  # shorthands of --policy-opt
        if value is not None:
            opts.append(f"{key}={value}")
    task = a.task if a.task is not None else PAIRS_PREFIX + a.pairs
    cfg = RunConfig(task=task, policy=a.policy, policy_options=(*opts,), trials=a.trials, seed=a.seed,  # type: ignore[arg-type]
                    split=a.split, json=a.json, resume=a.resume, workers=a.workers, on_policy_error=a.on_policy_error,
                    backend=a.backend, address=a.address, sensor=a.sensor, sensor_noise_scale=a.sensor_noise_scale,
                    outline_refinement=a.outline_refinement == "on")
    video = dict(directory=a.video, camera=a.video_camera, size=a.video_size, fps=a.video_fps, wrist=a.video_wrist, msaa=a.video_msaa)
    return cfg, video, a.report


def validate(cfg: RunConfig, video: dict) -> tuple[RunConfig, object]:
    """Every flag checked before anything runs or any file is written; returns the config with its policy
    options parsed, and the video spec (None without ``--video``)."""
    cfg = replace(cfg, policy_options=parse_policy_options(cfg.policy_options))
    if cfg.trials < 1:
        raise ConfigError(f"--trials {cfg.trials}: must be >= 1")
    if cfg.seed < 0:
        raise ConfigError(f"--seed {cfg.seed}: must be >= 0")
    if cfg.split not in SPLITS:
        raise UnknownNameError("split", cfg.split, SPLITS)
    run_sensor(cfg)
    check_backend(cfg.backend, cfg.workers, cfg.address)
    if cfg.backend == "local" and cfg.workers is None:
        cfg = replace(cfg, workers=1)
    if cfg.on_policy_error not in ON_POLICY_ERROR:
        raise UnknownNameError("--on-policy-error", cfg.on_policy_error, ON_POLICY_ERROR)
    if cfg.resume and not cfg.json:
        raise ConfigError("--resume needs --json PATH: the results file to continue")
    if cfg.json and Path(cfg.json).is_dir():
        raise ConfigError(f"--json {cfg.json}: is a folder; give a file path, e.g. {Path(cfg.json) / 'results.json'}")
    return cfg, (video_spec(video) if video.get("directory") else None)


def run_sensor(cfg: RunConfig) -> SensorModel:
    """The depth cameras' model of ``--sensor`` and ``--sensor-noise-scale``; ConfigError names a bad one."""
    k = cfg.sensor_noise_scale
    if not (math.isfinite(k) and k >= 0):
        raise ConfigError(f"--sensor-noise-scale {k}: must be a finite number >= 0 (0: the ideal sensor)")
    return get_sensor(cfg.sensor, k)


def video_spec(v: dict):
    from .sim.scene import CAMERAS
    from .sim.video import VideoSpec, parse_video_size, validate_camera, validate_fps

    w, h = parse_video_size(v["size"])
    validate_fps(v["fps"])
    validate_camera(v["camera"], CAMERAS)
    if not 0 <= v["msaa"] <= 8:
        raise ConfigError(f"--video-msaa {v['msaa']}: must be in 0..8")
    if Path(v["directory"]).exists() and not Path(v["directory"]).is_dir():
        raise ConfigError(f"--video {v['directory']}: exists and is not a folder")
    return VideoSpec(directory=v["directory"], camera=v["camera"], width=w, height=h, fps=v["fps"], wrist=v["wrist"], msaa=v["msaa"])


# ----------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    raw_cfg, video, report = parse_args(argv)
    policy, lock, pool = None, None, None
    try:
        cfg, vspec = validate(raw_cfg, video)
        report_dir = check_report_dir(report) if report else None
        if cfg.backend == "local":  # spawned workers import and warm up while the task and the policy load
            pool = open_pool("local", cfg.workers)
        if cfg.task.startswith(PAIRS_PREFIX):  # --pairs DIR: every pair the trials use is read before the first one
            task = pairs_task(Path(cfg.task[len(PAIRS_PREFIX):]))
            cfg = replace(cfg, task=task.name)
            if not (task.test_seeds if cfg.split == "test" else task.train_seeds):
                raise ConfigError(f"--split {cfg.split}: {cfg.task[len(PAIRS_PREFIX):]} has no {cfg.split} pairs "
                                  "(name them in its pairs.toml's [split])")
            for shape_seed in sorted({trial_shape_seed(task, s, cfg.split) for s in range(cfg.seed, cfg.seed + cfg.trials)}):
                task.make_pair(shape_seed)
        else:  # a name, or a path to a task file anywhere: the run, its results and its policy know the task's name
            task = get_task(cfg.task)
            cfg = replace(cfg, task=task.name)
        policy = make_policy(cfg.policy, task=cfg.task, options=cfg.policy_options)  # fails before any trial
        # rendering faults are the machine's, not results: the scan (any policy but the oracles) and the videos
        # need the offscreen renderer, so it is started once now
        check_gl_env(rendering=False)
        if vspec is not None or not policy.uses_ground_truth:
            check_renderer()
        json_path = check_output_file(cfg.json, "--json") if cfg.json else None  # a link is written through
        if vspec is not None:
            check_video_dir(vspec.directory)
        sha = task_file_digest(task)
        fingerprint = policy.fingerprint
        if json_path is not None:
            lock = ResultsLock(json_path).acquire()  # a second run writing this file is refused
        done = load_results(json_path, cfg, sha, fingerprint, outline_applies=task_outline(task) is not None) if cfg.resume else []
        if pool is None:  # Ray starts (or joins) last: seconds, and only for a run that will happen
            pool = open_pool(cfg.backend, cfg.workers, cfg.address)
            cfg = replace(cfg, workers=pool.workers)
    except SimAssemblyError as exc:
        if lock is not None:
            lock.release()
        if pool is not None:
            pool.close()
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BaseException:
        if pool is not None:
            pool.close()
        raise
    finally:
        if policy is not None:
            policy.close()  # the trials build their own (in each worker)
    try:
        return _run(cfg, task, vspec, json_path, done, sha, fingerprint, pool, report_dir,
                    shlex.join(["python", "-m", "simassembly.run", *(sys.argv[1:] if argv is None else argv)]))
    finally:
        try:
            pool.close()
        finally:
            if lock is not None:
                lock.release()


def _run(cfg: RunConfig, task, vspec, json_path: Path | None, done: list[TrialResult], sha: str | None,
         fingerprint: str | None, pool: TrialPool, report_dir: Path | None = None, command: str = "") -> int:
    """The trials of a validated run; results rewritten into ``json_path`` after each one, the report (if asked)
    written at the end."""
    from tqdm import tqdm

    if json_path is not None and not cfg.resume and json_path.exists():
        print(f"note: overwriting {cfg.json} (use --resume to continue it)", file=sys.stderr)
    have = {r.seed for r in done}
    sensor = run_sensor(cfg)
    jobs = (TrialJob(task, cfg.policy, s, cfg.split, cfg.policy_options, vspec, sensor=sensor,
                     outline_refinement=cfg.outline_refinement)
            for s in range(cfg.seed, cfg.seed + cfg.trials) if s not in have)
    if cfg.resume:
        print(f"resuming {cfg.json}: {len(done)} of {cfg.trials} trials done, {cfg.trials - len(done)} to run", file=sys.stderr)
    results: list[TrialResult] = list(done)
    t0 = time.perf_counter()
    bar = tqdm(total=cfg.trials, initial=len(done), desc=f"{cfg.task}/{cfg.policy}", unit="trial", file=sys.stderr)

    def record(job: TrialJob, r: TrialResult) -> None:
        results.append(r)
        bar.update(1)
        scored = counted(results)
        bar.set_postfix_str(f"{sum(x.success for x in scored)}/{len(scored)} ok")
        if json_path is not None:
            write_json_atomic(json_path, summarize(cfg, results, sha, fingerprint))
        if r.failure in INFRASTRUCTURE_FAILURES and cfg.on_policy_error == "stop":
            raise PolicyStopped(f"seed {r.seed}: {r.failure}: {r.detail}")

    if json_path is not None and len(done) == cfg.trials:
        write_json_atomic(json_path, summarize(cfg, results, sha, fingerprint))
    try:
        execute_jobs(jobs, cfg.workers, record, pool=pool)
    except OSError as exc:  # e.g. the results file's folder is not writable
        bar.close()
        print(f"\nerror: cannot write results: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except (KeyboardInterrupt, WorkerDiedError, PolicyStopped, InfrastructureError) as exc:
        bar.close()
        if json_path is not None:  # an interrupt can land between a trial's end and its write: keep every one
            try:
                write_json_atomic(json_path, summarize(cfg, results, sha, fingerprint))
            except OSError as write_exc:
                print(f"\nerror: cannot write results: {write_exc}", file=sys.stderr)
        _write_report(report_dir, summarize(cfg, results, sha, fingerprint), vspec, command)  # after the results file
        kept = f" and kept in {cfg.json}; continue with the same command plus --resume" if cfg.json else " (no --json: not kept)"
        why = ("interrupted" if isinstance(exc, KeyboardInterrupt) else
               f"stopped: the policy failed ({exc}); --on-policy-error continue would go on" if isinstance(exc, PolicyStopped)
               else f"stopped: the machine failed, not the robot ({exc})" if isinstance(exc, InfrastructureError)
               else f"error: {exc}")
        n_done = len(counted(results))
        print(f"\n{why}: {n_done} of {cfg.trials} trials finished{kept}", file=sys.stderr)
        return EXIT_INTERRUPTED if isinstance(exc, KeyboardInterrupt) else EXIT_FAILED
    bar.close()
    results.sort(key=lambda r: r.seed)
    s = summarize(cfg, results, sha, fingerprint)
    print(format_table(results))
    rate = f"{100 * s['success_rate']:.0f}%" if s["success_rate"] is not None else "no scored trial"
    print(f"\n{cfg.task} / {cfg.policy}: {s['successes']}/{s['n_trials']} successes "
          f"({rate}), 95% lower bound {100 * s['success_lower_bound_95']:.0f}% "
          f"[{time.perf_counter() - t0:.0f} s{f', {cfg.workers} workers' if cfg.workers > 1 else ''}"
          f"{', on Ray' if cfg.backend == 'ray' else ''}]")
    latencies = sorted(1000 * r.timings["predict"] for r in results if "predict" in r.timings)
    if latencies:
        print(f"policy latency: median {statistics.median(latencies):.0f} ms, max {latencies[-1]:.0f} ms per trial")
    if s["n_infrastructure_failures"]:
        print(f"warning: {s['n_infrastructure_failures']} trial(s) ended in a policy failure, not counted; "
              "--resume runs them again", file=sys.stderr)
    if vspec is not None:
        ran = [r for r in results if "video" in r.timings]
        if ran:
            per = sum(r.timings["video"] for r in ran) / len(ran)
            print(f"videos: {len(ran)} in {vspec.directory}, rendering {per:.1f} s per trial")
    if any(not math.isfinite(r.t_err_mm) for r in counted(results)):
        print("warning: some final errors are not finite", file=sys.stderr)
    if not _write_report(report_dir, s, vspec, command):
        return EXIT_FAILED
    return EXIT_FAILED if s["n_infrastructure_failures"] else 0


def _write_report(report_dir: Path | None, summary: dict, vspec, command: str) -> bool:
    """The HTML report of the trials in ``summary`` (nothing without ``--report``); False, with a message, when
    the folder cannot be written."""
    if report_dir is None:
        return True
    from .provenance import git_commit

    try:
        path = write_report([summary], report_dir, vspec.directory if vspec is not None else None,
                            commit=git_commit(report_dir), command=command)
    except OSError as exc:
        print(f"error: cannot write the report in {report_dir}: {exc}", file=sys.stderr)
        return False
    print(f"report: {path}", file=sys.stderr)
    return True


if __name__ == "__main__":
    sys.exit(main())
