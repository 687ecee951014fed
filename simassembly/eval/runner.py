"""The job runner: trials as picklable jobs, run serially or in spawned worker processes.

A :class:`TrialJob` is everything one trial needs (the task as read, the run spec of ``eval/spec.py``, the
seed), so a worker process can run it with nothing else. ``execute_jobs`` hands
each result to a callback in the parent as soon as it ends, which is where results files are
rewritten (``eval/results.py``): an interrupted run keeps what finished.
"""

from __future__ import annotations

import itertools
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from ..errors import ConfigError, InfrastructureError, PolicyError, SimAssemblyError
from ..policies import PolicyOptions, make_policy
from ..tasks import TaskSpec
from .spec import RunSpec
from .trial import TrialResult, failed_result, run_trial

if TYPE_CHECKING:
    from ..policies import Policy
    from ..sim.video import VideoSpec

MAX_WORKERS = 64


ON_POLICY_ERROR = ("stop", "continue")


class WorkerDiedError(SimAssemblyError):
    """A worker process ended without returning its trials (crash, OOM kill)."""


# ----------------------------------------------------------------------------- trials (serial or in workers)
@dataclass(frozen=True, eq=False)  # eq=False: hashed by identity (a run keys its jobs)
class TrialJob:
    """Everything a (possibly spawned) process needs to run one trial, built from the run spec; picklable."""

    task: TaskSpec  # the task as read once by the parent: workers never re-read the task file
    spec: RunSpec  # what the batch asks for (policy, its options, sensor, refinement, split)
    seed: int
    video: VideoSpec | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.spec, RunSpec):
            raise ConfigError(f"TrialJob.spec = {self.spec!r}: expected a RunSpec (eval/spec.py)")


PolicyKey = tuple[str, PolicyOptions, str]  # spec, options, task (learned policies load per task)


_WORKER_POLICIES: dict[PolicyKey, Policy] = {}  # a worker process builds each policy once


def run_job(job: TrialJob, policies: dict[PolicyKey, Policy], on_tick: Callable | None = None) -> TrialResult:
    """One trial, its policy from ``policies`` (built by make_policy on first use). A policy that fails
    (:class:`PolicyError`) gives a ``policy_error`` result; a bug inside the trial an ``internal_error``
    one; either way the other trials go on (the caller decides whether a policy error stops the run)."""
    task, spec = job.task, job.spec
    key = (spec.policy, spec.policy_options, task.name)
    if key not in policies:
        try:
            policies[key] = make_policy(spec.policy, task=task.name, options=spec.policy_options)
        except (PolicyError, ConfigError) as exc:  # e.g. a policy server that went away between trials
            return failed_result(task, spec.policy, job.seed, spec.split, "policy_error", f"{type(exc).__name__}: {exc}")
    policy = policies[key]
    video = None
    if job.video is not None:
        from ..sim.video import TrialVideo

        video = TrialVideo(job.video, task.name, spec.policy, job.seed)
    ticks = [f for f in (video.on_tick if video else None, on_tick) if f is not None]
    tick = ticks[0] if len(ticks) == 1 else (lambda scene: [f(scene) for f in ticks]) if ticks else None
    try:
        r = run_trial(task, policy, job.seed, split=spec.split, on_tick=tick, policy_name=spec.policy,
                      sensor=spec.sensor_model(), refinement_config=spec.refinement())
    except KeyboardInterrupt:
        if video:
            video.close()
        raise
    except PolicyError as exc:
        r = failed_result(task, spec.policy, job.seed, spec.split, "policy_error", str(exc))
    except InfrastructureError:  # the renderer or the disk failed: not a result, the run stops
        if video:
            video.close()
        raise
    except Exception as exc:
        traceback.print_exc(file=sys.stderr)
        r = failed_result(task, spec.policy, job.seed, spec.split, "internal_error", f"{type(exc).__name__}: {exc}")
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

            scene = build_trial_scene(task, trial_shape_seed(task, job.seed, job.spec.split), trial_rng(job.seed))
        video.finish(r.success, r.failure, r.detail, scene=scene)
    except Exception as exc:  # a broken video must not lose the trial
        video.close()
        print(f"warning: video for seed {job.seed} failed: {type(exc).__name__}: {exc}", file=sys.stderr)
    if "simulate" in r.timings:
        r.timings["simulate"] -= render_in_loop
    r.timings["video"] = video.render_time


def _sigterm_as_interrupt(signum: int, frame) -> None:
    # a SIGTERM (a scheduler, `kill`, a CI timeout) ends a run as Ctrl-C does: the workers are ended and the trials
    # that finished are kept; Python's default would kill this process alone and leave the workers running
    raise KeyboardInterrupt(f"signal {signum}")


def _worker_init() -> None:
    # Ctrl-C reaches the whole process group: the parent handles it and ends the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def warm_up() -> None:
    """Pay a fresh process's one-off costs before its first trial: the simulator imports (this module's)
    and the first compile of the robot model, after which MuJoCo's mesh cache makes compiles cheap."""
    from ..sim import robot

    robot.robot_spec().compile()


def _worker_run(job: TrialJob) -> TrialResult:
    return run_job(job, _WORKER_POLICIES)


def _close_all(policies: dict[PolicyKey, Policy]) -> None:
    for policy in policies.values():
        try:
            policy.close()
        except Exception as exc:  # closing must not hide the run's own outcome
            print(f"warning: closing policy {policy.name!r} failed: {type(exc).__name__}: {exc}", file=sys.stderr)
    policies.clear()


class TrialPool(Protocol):
    """Where trials run (docs/guides/ray.md, "Pools"): :class:`LocalPool` or ``eval.ray_backend.RayPool``.

    A pool is started once per command and kept for all its jobs (compare and regress pass every row
    through one pool), so each worker imports once and keeps its caches: the compiled IK model, the
    loaded networks, MuJoCo's mesh cache, CoACD pieces read from disk.
    """

    workers: int

    def run(self, jobs: Iterable[TrialJob], on_result: Callable[[TrialJob, TrialResult], None]) -> None: ...

    def close(self) -> None: ...


class LocalPool:
    """``workers`` trial processes on this machine: this one plus ``workers - 1`` spawned workers.

    The workers are spawned, and start importing and warming up (:func:`warm_up`), as soon as the pool
    is made, so a front end makes it right after checking its arguments and the workers get ready while
    it loads the task and the policy. This process runs trials too: it is warm already, and on a small
    machine an idle parent would waste a core.
    """

    def __init__(self, workers: int):
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS:
            raise ConfigError(f"workers {workers!r}: must be an integer in 1..{MAX_WORKERS}")
        self.workers = workers
        self._policies: dict[PolicyKey, Policy] = {}  # this process's
        self._adopted: set[PolicyKey] = set()  # the caller's policy objects: used here, never closed here
        self._executor = None
        self._sigterm_before = None  # the SIGTERM handler to put back on close (None: not changed)
        if workers > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self._executor = ProcessPoolExecutor(max_workers=workers - 1, mp_context=mp.get_context("spawn"),
                                                 initializer=_worker_init)
            if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
                self._sigterm_before = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
            for _ in range(workers - 1):  # one submit per worker: each spawns a process (none is idle yet)
                self._executor.submit(warm_up)

    def adopt(self, spec: str, task: str, policy: Policy, options: PolicyOptions = ()) -> None:
        """Run the trials of ``spec`` on ``task`` with ``policy``, an object of this process (the caller keeps
        it, and closes it). Only a pool without workers can: a spawned worker cannot see the object."""
        if self._executor is not None:
            raise ConfigError(f"policy {spec!r} is an object of this process: its trials cannot run in the "
                              f"{self.workers - 1} spawned workers; use workers=1")
        key = (spec, tuple(options), task)
        self._policies[key] = policy
        self._adopted.add(key)

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run(self, jobs: Iterable[TrialJob], on_result: Callable[[TrialJob, TrialResult], None]) -> None:
        """Every job of ``jobs`` (consumed lazily: at most two per worker queued), ``on_result`` here as each ends.

        Raises KeyboardInterrupt (workers ended), :class:`WorkerDiedError`, or whatever ``on_result``
        raises to stop the run; results already passed to ``on_result`` are the caller's to keep.
        """
        it = iter(jobs)
        if self._executor is None:
            for job in it:
                on_result(job, run_job(job, self._policies))
            return
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        pending: dict = {}

        unfinished: list[TrialJob] = []  # taken from ``jobs`` and not yet handed to on_result, in the order taken

        def submit(n: int) -> None:
            for job in itertools.islice(it, n):
                unfinished.append(job)
                pending[self._executor.submit(_worker_run, job)] = job

        def deliver(done) -> None:
            for fut in sorted(done, key=lambda f: pending[f].seed):
                job = pending.pop(fut)
                r = fut.result()
                unfinished.remove(job)
                on_result(job, r)
                submit(1)

        try:
            submit(2 * (self.workers - 1))
            while True:
                deliver([f for f in pending if f.done()])
                job = next(it, None)
                if job is None:
                    break
                on_result(job, run_job(job, self._policies))  # this process's share
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                deliver(done)
        except BrokenProcessPool as exc:  # from a result or from the next submit: a worker was killed (OOM, kill -9)
            self._terminate()
            lost = sorted(j.seed for j in unfinished)
            raise WorkerDiedError(f"a worker process died ({exc or type(exc).__name__}); trials of seeds {lost} did not "
                                  "finish") from None
        except BaseException:
            self._terminate()
            raise

    def _terminate(self) -> None:
        pool, self._executor = self._executor, None
        if pool is None:
            return
        terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
        if terminate is not None:
            terminate()
            return
        for p in list(getattr(pool, "_processes", {}).values()):
            if p.is_alive():
                p.terminate()
        pool.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        """End the workers and close this process's policies; the pool cannot be used again."""
        pool, self._executor = self._executor, None
        if self._sigterm_before is not None:
            signal.signal(signal.SIGTERM, self._sigterm_before)
            self._sigterm_before = None
        try:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
        finally:
            for key in self._adopted:
                self._policies.pop(key, None)
            _close_all(self._policies)


def execute_jobs(jobs: Iterable[TrialJob], workers: int, on_result: Callable[[TrialJob, TrialResult], None],
                 pool: TrialPool | None = None) -> None:
    """Run ``jobs`` on ``pool``, or on a :class:`LocalPool` of ``workers`` made and closed for this call;
    ``on_result`` in this process as each trial ends (see :meth:`LocalPool.run`)."""
    if pool is not None:
        pool.run(jobs, on_result)
        return
    with LocalPool(workers) as local:
        local.run(jobs, on_result)
