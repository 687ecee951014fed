"""The job runner: trials as picklable jobs, run serially or in spawned worker processes.

``RunConfig`` is what one ``python -m simassembly.run`` invocation asks for; a :class:`TrialJob` is
everything one trial needs, so a worker process can run it with nothing else. ``execute_jobs`` hands
each result to a callback in the parent as soon as it ends, which is where results files are
rewritten (``eval/results.py``): an interrupted run keeps what finished.
"""

from __future__ import annotations

import itertools
import signal
import sys
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..errors import ConfigError, InfrastructureError, PolicyError, SimAssemblyError
from ..policies import PolicyOptions, make_policy
from ..tasks import TaskSpec
from .trial import TrialResult, failed_result, run_trial

if TYPE_CHECKING:
    from ..policies import Policy
    from ..sim.video import VideoSpec

MAX_WORKERS = 64


ON_POLICY_ERROR = ("stop", "continue")


@dataclass(frozen=True)
class RunConfig:
    """What one run asks for. ``policy`` is a policy spec (``policies/registry.py``) and ``policy_options``
    its options as sorted (key, value) string pairs; both are part of what ``--resume`` must match."""

    task: str
    policy: str = "twobytwo"
    policy_options: PolicyOptions = ()
    trials: int = 10
    seed: int = 0
    split: str = "test"
    json: str | None = None
    resume: bool = False
    workers: int = 1
    on_policy_error: str = "stop"  # a policy_error trial stops the run ("stop") or the run goes on ("continue")
    video: str | None = None  # folder for one mp4 per trial
    video_camera: str = "cam_left"
    video_size: str = "320x240"  # of each view [px]
    video_fps: float = 20.0
    video_wrist: bool = True
    video_msaa: int = 0  # offscreen multisamples; 4 looks smoother and renders ~2x slower on Mesa


class WorkerDiedError(SimAssemblyError):
    """A worker process ended without returning its trials (crash, OOM kill)."""


# ----------------------------------------------------------------------------- trials (serial or in workers)
@dataclass(frozen=True, eq=False)  # eq=False: hashed by identity (a run keys its jobs)
class TrialJob:
    """Everything a (possibly spawned) process needs to run one trial; picklable."""

    task: TaskSpec  # the spec as read once by the parent: workers never re-read the task file
    policy: str  # a policy spec
    seed: int
    split: str = "test"
    policy_options: PolicyOptions = ()
    video: VideoSpec | None = None


PolicyKey = tuple[str, PolicyOptions, str]  # spec, options, task (learned policies load per task)


_WORKER_POLICIES: dict[PolicyKey, Policy] = {}  # a worker process builds each policy once


def run_job(job: TrialJob, policies: dict[PolicyKey, Policy], on_tick: Callable | None = None) -> TrialResult:
    """One trial, its policy from ``policies`` (built by make_policy on first use). A policy that fails
    (:class:`PolicyError`) gives a ``policy_error`` result; a bug inside the trial an ``internal_error``
    one; either way the other trials go on (the caller decides whether a policy error stops the run)."""
    task = job.task
    key = (job.policy, job.policy_options, task.name)
    if key not in policies:
        try:
            policies[key] = make_policy(job.policy, task=task.name, options=job.policy_options)
        except (PolicyError, ConfigError) as exc:  # e.g. a policy server that went away between trials
            return failed_result(task, job.policy, job.seed, job.split, "policy_error", f"{type(exc).__name__}: {exc}")
    policy = policies[key]
    video = None
    if job.video is not None:
        from ..sim.video import TrialVideo

        video = TrialVideo(job.video, task.name, job.policy, job.seed)
    ticks = [f for f in (video.on_tick if video else None, on_tick) if f is not None]
    tick = ticks[0] if len(ticks) == 1 else (lambda scene: [f(scene) for f in ticks]) if ticks else None
    try:
        r = run_trial(task, policy, job.seed, split=job.split, on_tick=tick, policy_name=job.policy)
    except KeyboardInterrupt:
        if video:
            video.close()
        raise
    except PolicyError as exc:
        r = failed_result(task, job.policy, job.seed, job.split, "policy_error", str(exc))
    except InfrastructureError:  # the renderer or the disk failed: not a result, the run stops
        if video:
            video.close()
        raise
    except Exception as exc:
        traceback.print_exc(file=sys.stderr)
        r = failed_result(task, job.policy, job.seed, job.split, "internal_error", f"{type(exc).__name__}: {exc}")
    if video is not None:
        _finish_video(video, job, task, r)
    return r


def _finish_video(video, job: TrialJob, task: TaskSpec, r: TrialResult) -> None:
    render_in_loop = video.render_time  # spent inside the simulate phase
    scene = None
    try:
        if video.n_frames == 0:  # ended before the first tick (e.g. unreachable): a still of the start
            from ..seeding import trial_rng
            from ..sim.scene import build_trial_scene
            from .trial import trial_shape_seed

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


def _close_all(policies: dict[PolicyKey, Policy]) -> None:
    for policy in policies.values():
        try:
            policy.close()
        except Exception as exc:  # closing must not hide the run's own outcome
            print(f"warning: closing policy {policy.name!r} failed: {type(exc).__name__}: {exc}", file=sys.stderr)


def execute_jobs(jobs: Iterable[TrialJob], workers: int, on_result: Callable[[TrialJob, TrialResult], None]) -> None:
    """Run ``jobs`` serially (workers 1) or in ``workers`` spawned processes; ``on_result`` in the parent as each ends.

    ``jobs`` is consumed lazily (at most two per worker are queued), so memory does not grow with the
    number of trials. Raises KeyboardInterrupt (workers ended), :class:`WorkerDiedError`, or whatever
    ``on_result`` raises to stop the run; results already passed to ``on_result`` are the caller's to keep.
    """
    it = iter(jobs)
    if workers <= 1:
        policies: dict[PolicyKey, Policy] = {}
        try:
            for job in it:
                on_result(job, run_job(job, policies))
        finally:
            _close_all(policies)
        return
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=_worker_init)
    try:
        pending = {}
        for job in itertools.islice(it, 2 * workers):
            pending[pool.submit(_worker_run, job)] = job
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=lambda f: pending[f].seed):
                job = pending.pop(fut)
                try:
                    r = fut.result()
                except BrokenProcessPool as exc:
                    lost = sorted(j.seed for j in [job, *pending.values()])
                    raise WorkerDiedError(f"a worker process died ({exc}); trials of seeds {lost} did not finish") from None
                on_result(job, r)
                for nxt in itertools.islice(it, 1):
                    pending[pool.submit(_worker_run, nxt)] = nxt
    except BaseException:
        _terminate(pool)
        raise
    pool.shutdown(wait=True)
