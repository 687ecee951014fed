"""The CLI: N seeded robot trials of one task and policy, a table, the success rate and its lower bound.

    python -m simassembly.run --task bread|PATH.toml | --pairs DIR  --trials 10 [--policy SPEC [--policy-opt KEY=VALUE ...]]
        [--seed S] [--out PATH [--resume | --fresh]] [--workers N] [--backend local|ray [--address HOST:PORT]]
        [--on-policy-error stop|continue] [--sensor NAME [--sensor-noise-scale K]] [--outline-refinement on|off]
        [--video DIR [--video-camera CAM] [--video-size WxH] [--video-fps F]] [--report DIR]

The flags that say what runs (policy, its options, sensor, refinement, split, seeds) are built from the run
spec's fields (``eval/spec.py``), so every command that runs trials spells and defaults them the same way.
``--policy`` defaults to ``twobytwo``, the paper's network; ``oracle`` (the true poses) measures the
pipeline's own ceiling. ``--sensor`` defaults to ``realistic``, a RealSense D415-class depth camera
(``sim/sensor.py``); ``ideal`` is the exact render. A spec may also name an installed plugin, ``package.module:Factory`` or
``remote://HOST:PORT`` (``python -m simassembly.serve``); ``--checkpoint PATH`` and ``--pose-noise MM,DEG``
are shorthands for ``--policy-opt checkpoint=PATH`` and ``--policy-opt pose_noise=MM,DEG``. A trial the
policy fails (it raised, returned a non-rigid pose, its server went away) is a ``policy_error``:
excluded from the success rate; ``--on-policy-error stop`` (the default) then ends the run (exit 1,
finished trials kept, ``--resume`` runs the rest), ``continue`` goes on.

Trial i uses seed S+i (shape ``test_seeds[(S+i) % n_test]``). With ``--out`` (old spelling ``--json``) the
results file, a trial store (``eval/store.py``), is rewritten atomically after every trial, so an interrupted
(Ctrl-C) or killed run keeps what finished, and ``--resume`` runs only the seeds the file lacks; it refuses a
file written for another task, policy, sensor, model or pipeline version. An existing file is refused unless
``--resume`` continues it or ``--fresh`` starts it over.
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
from dataclasses import dataclass, replace
from pathlib import Path

from .cli import add_fresh_argument, add_out_argument
from .errors import ConfigError, InfrastructureError, SimAssemblyError, UnknownNameError
from .eval.backends import add_backend_arguments, check_backend, open_pool
from .eval.batch import Batch, run_batches
from .eval.report import check_report_dir, write_report
from .eval.results import INFRASTRUCTURE_FAILURES, counted, format_table, open_run_store, summarize, trial_from_json
from .eval.runner import ON_POLICY_ERROR, TrialPool, WorkerDiedError
from .eval.spec import RunSpec, add_spec_arguments, spec_from_args
from .eval.trial import TrialResult, trial_shape_seed
from .outputs import check_output_file
from .policies import make_policy
from .sim.renderer import check_gl_env, check_renderer
from .sim.video import check_video_dir
from .tasks import get_task, task_choices
from .tasks.loader import pairs_task

EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_FAILED = 2, 130, 1


class PolicyStopped(SimAssemblyError):
    """A trial ended in ``policy_error`` and the run was asked to stop on it."""


@dataclass(frozen=True)
class RunSettings:
    """How a run goes, beside what it asks for (the spec): none of it changes a trial's outcome."""

    out: str | None = None  # the results file
    resume: bool = False
    fresh: bool = False
    pairs: str | None = None  # a folder of mesh pairs instead of a task
    workers: int | None = 1  # None: the backend's default (Ray: every CPU of the cluster)
    backend: str = "local"
    address: str | None = None
    on_policy_error: str = "stop"
    report: str | None = None


# ----------------------------------------------------------------------------- argv -> spec and settings
def parse_args(argv: list[str] | None) -> argparse.Namespace:
    from .sim.scene import CAMERAS

    p = argparse.ArgumentParser(prog="python -m simassembly.run", description="Robot assembly trials in MuJoCo.")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--task", help=f"one of: {task_choices()}; or PATH.toml, a task file anywhere")
    which.add_argument("--pairs", metavar="DIR", help="a folder of mesh pair folders instead of a task: trial seed s uses "
                       "the pair folder test[s %% n] of the folders in sorted order (docs/guides/own_objects.md, \"Mesh pairs\")")
    add_spec_arguments(p)
    p.add_argument("--pose-noise", default=None, help="noisy-oracle error MM,DEG (= --policy-opt pose_noise=MM,DEG) [30,20]")
    p.add_argument("--checkpoint", default=None, help="learned policies: checkpoint file (= --policy-opt checkpoint=PATH) "
                   "[policies/<policy>/<task>.pt]")
    add_out_argument(p, "the results file, rewritten atomically after each trial (eval/store.py)", old=("--json",))
    p.add_argument("--resume", action="store_true", help="continue the run in --out: only the seeds it lacks")
    add_fresh_argument(p, "start --out over when it exists (without --resume or --fresh an existing file is refused)")
    add_backend_arguments(p, default_workers=None)
    p.add_argument("--on-policy-error", default="stop", help=f"one of {', '.join(ON_POLICY_ERROR)} [stop]")
    p.add_argument("--video", default=None, metavar="DIR", help="write DIR/<task>_<policy>_seed<S>.mp4 per trial")
    p.add_argument("--video-camera", default="cam_left", help=f"scene camera, one of {', '.join(CAMERAS)} [cam_left]")
    p.add_argument("--video-size", default="320x240", help="WxH of each view [320x240]")
    p.add_argument("--video-fps", type=float, default=20.0, help="frames per simulated second [20]")
    p.add_argument("--report", default=None, metavar="DIR", help="write an HTML report DIR/index.html of the run")
    p.add_argument("--no-video-wrist", dest="video_wrist", action="store_false", help="scene camera only, no wrist view")
    p.add_argument("--video-msaa", type=int, default=0, help="multisamples per pixel, 0..8 (4: smoother, ~2x slower) [0]")
    return p.parse_args(argv)


def validate(a: argparse.Namespace) -> tuple[RunSpec, RunSettings, object]:
    """Every flag checked before anything runs or any file is written: the spec (its task resolved later), the
    settings, and the video spec (None without ``--video``)."""
    opts = list(a.spec_policy_options or [])
    for key, value in (("pose_noise", a.pose_noise), ("checkpoint", a.checkpoint)):  # shorthands of --policy-opt
        if value is not None:
            opts.append(f"{key}={value}")
    a.spec_policy_options = opts
    spec = spec_from_args(a, task=a.task or "")
    how = RunSettings(out=a.out, resume=a.resume, fresh=a.fresh, pairs=a.pairs, workers=a.workers, backend=a.backend,
                      address=a.address, on_policy_error=a.on_policy_error, report=a.report)
    check_backend(how.backend, how.workers, how.address)
    if how.backend == "local" and how.workers is None:
        how = replace(how, workers=1)
    if how.on_policy_error not in ON_POLICY_ERROR:
        raise UnknownNameError("--on-policy-error", how.on_policy_error, ON_POLICY_ERROR)
    if how.resume and how.fresh:
        raise ConfigError("--resume and --fresh: continue the results file, or start it over, not both")
    if how.resume and not how.out:
        raise ConfigError("--resume needs --out PATH: the results file to continue")
    if how.out and Path(how.out).is_dir():
        raise ConfigError(f"--out {how.out}: is a folder; give a file path, e.g. {Path(how.out) / 'results.json'}")
    video = dict(directory=a.video, camera=a.video_camera, size=a.video_size, fps=a.video_fps, wrist=a.video_wrist, msaa=a.video_msaa)
    if a.video is None:  # a video flag that would do nothing is a mistake to say, not to ignore
        given = [flag for flag, value, default in (("--video-camera", a.video_camera, "cam_left"), ("--video-size", a.video_size, "320x240"),
                                                   ("--video-fps", a.video_fps, 20.0), ("--no-video-wrist", a.video_wrist, True),
                                                   ("--video-msaa", a.video_msaa, 0)) if value != default]
        if given:
            raise ConfigError(f"{', '.join(given)}: set{'s' if len(given) == 1 else ''} up the videos, so it needs --video DIR")
    return spec, how, video_spec(video) if video.get("directory") else None


def load_task(spec: RunSpec, how: RunSettings):
    """The run's task: a name, a task file anywhere, or (``--pairs``) a folder of mesh pairs, every pair the
    trials use read before the first one."""
    if how.pairs is None:
        return get_task(spec.task)
    task = pairs_task(Path(how.pairs))
    if not (task.test_seeds if spec.split == "test" else task.train_seeds):
        raise ConfigError(f"--split {spec.split}: {how.pairs} has no {spec.split} pairs (name them in its pairs.toml's [split])")
    for shape_seed in sorted({trial_shape_seed(task, s, spec.split) for s in spec.seeds}):
        task.make_pair(shape_seed)
    return task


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
    a = parse_args(argv)
    policy, store, pool = None, None, None
    try:
        spec, how, vspec = validate(a)
        report_dir = check_report_dir(how.report) if how.report else None
        if how.backend == "local":  # spawned workers import and warm up while the task and the policy load
            pool = open_pool("local", how.workers)
        task = load_task(spec, how)
        spec = replace(spec, task=task.name)  # the run, its results and its policy know the task by its name
        policy = make_policy(spec.policy, task=spec.task, options=spec.policy_options)  # fails before any trial
        # rendering faults are the machine's, not results: the scan (any policy but the oracles) and the videos
        # need the offscreen renderer, so it is started once now
        check_gl_env(rendering=False)
        if vspec is not None or not policy.uses_ground_truth:
            check_renderer()
        out_path = check_output_file(how.out, "--out") if how.out else None  # a link is written through
        if vspec is not None:
            check_video_dir(vspec.directory)
        fingerprint = policy.fingerprint
        if out_path is not None:
            store = open_run_store(out_path, spec, task, fingerprint, resume=how.resume, fresh=how.fresh)  # locked
        if pool is None:  # Ray starts (or joins) last: seconds, and only for a run that will happen
            pool = open_pool(how.backend, how.workers, how.address)
            how = replace(how, workers=pool.workers)
    except SimAssemblyError as exc:
        if store is not None:
            store.close()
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
        batch = Batch(task, spec, store)
        return _run(batch, how, vspec, fingerprint, pool, report_dir,
                    shlex.join(["python", "-m", "simassembly.run", *(sys.argv[1:] if argv is None else argv)]))
    finally:
        try:
            pool.close()
        finally:
            if store is not None:
                store.close()


def _run(batch: Batch, how: RunSettings, vspec, fingerprint: str | None, pool: TrialPool, report_dir: Path | None = None,
         command: str = "") -> int:
    """The trials of a validated run; its results file rewritten after each one, the report (if asked) at the end."""
    spec, store = batch.spec, batch.store
    done = [trial_from_json(r, f"{how.out}") for r in store.records] if store is not None else []
    results: list[TrialResult] = list(done)

    def summary() -> dict:
        return summarize(spec, results, batch.task.sha256, fingerprint)

    def keep(b: Batch, cell, r: TrialResult) -> None:
        results.append(r)
        if store is not None:
            store.extra = {k: v for k, v in summary().items() if k != "trials"}
        if r.failure in INFRASTRUCTURE_FAILURES and how.on_policy_error == "stop":
            raise PolicyStopped(f"seed {r.seed}: {r.failure}: {r.detail}")

    if how.resume:
        print(f"resuming {how.out}: {len(done)} of {spec.trials} trials done, {spec.trials - len(done)} to run", file=sys.stderr)
    if store is not None:
        store.extra = {k: v for k, v in summary().items() if k != "trials"}
        store.save()
    t0 = time.perf_counter()
    try:
        run_batches([batch], pool, keep, video=vspec, progress=f"{spec.task}/{spec.policy}")
    except OSError as exc:  # e.g. the results file's folder is not writable
        print(f"\nerror: cannot write results: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except (KeyboardInterrupt, WorkerDiedError, PolicyStopped, InfrastructureError) as exc:
        _write_report(report_dir, summary(), vspec, command)  # after the results file (the batch runner saved it)
        kept = f" and kept in {how.out}; continue with the same command plus --resume" if how.out else " (no --out: not kept)"
        why = ("interrupted" if isinstance(exc, KeyboardInterrupt) else
               f"stopped: the policy failed ({exc}); --on-policy-error continue would go on" if isinstance(exc, PolicyStopped)
               else f"stopped: the machine failed, not the robot ({exc})" if isinstance(exc, InfrastructureError)
               else f"error: {exc}")
        print(f"\n{why}: {len(counted(results))} of {spec.trials} trials finished{kept}", file=sys.stderr)
        return EXIT_INTERRUPTED if isinstance(exc, KeyboardInterrupt) else EXIT_FAILED
    results.sort(key=lambda r: r.seed)
    s = summary()
    print(format_table(results))
    _print_summary(spec, how, s, results, vspec, time.perf_counter() - t0)
    if not _write_report(report_dir, s, vspec, command):
        return EXIT_FAILED
    return EXIT_FAILED if s["n_infrastructure_failures"] else 0


def _print_summary(spec: RunSpec, how: RunSettings, s: dict, results: list[TrialResult], vspec, seconds: float) -> None:
    rate = f"{100 * s['success_rate']:.0f}%" if s["success_rate"] is not None else "no scored trial"
    print(f"\n{spec.task} / {spec.policy} / sensor {spec.sensor}: {s['successes']}/{s['n_trials']} successes "
          f"({rate}), 95% lower bound {100 * s['success_lower_bound_95']:.0f}% "
          f"[{seconds:.0f} s{f', {how.workers} workers' if how.workers > 1 else ''}"
          f"{', on Ray' if how.backend == 'ray' else ''}]")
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
