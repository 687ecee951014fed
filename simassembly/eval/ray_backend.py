"""Trials on Ray (docs/guides/ray.md, "Running on Ray"): one actor per worker, each keeping its caches.

:class:`RayPool` has the interface of ``eval.runner.LocalPool``. Each actor is a long-lived Ray
worker process that runs :func:`eval.runner.run_job` with its own policy cache, so the compiled IK
model, the loaded networks and MuJoCo's mesh cache are built once per actor, not per trial. Results
come back to this process as each trial ends and go to the same ``on_result`` callback (the run's
atomic results file), so streaming, ``--resume`` and the per-seed outcomes are those of a local run.

Without an address a local Ray instance is started for the command and stopped at its end; with
one (``HOST:PORT`` of a running head node, or ``auto``) the command joins that cluster as a driver
and leaves it running. Every node must have the same simassembly installed: each actor reports the
digest of its installed package (code and shipped data) and a mismatch stops the run before any
trial, since trials on a different code or checkpoint would be silently wrong.
"""

from __future__ import annotations

import itertools
import os
import socket
import sys
from collections.abc import Callable, Iterable

from ..errors import ConfigError, InfrastructureError
from ..provenance import package_digest
from .runner import _WORKER_POLICIES, TrialJob, WorkerDiedError, run_job, warm_up
from .trial import TrialResult

MAX_RAY_WORKERS = 4096
# the env a worker needs to behave as this process does: the renderer backend and the CoACD cache folder
_FORWARDED_ENV = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "SIMASSEMBLY_CACHE")
_OBJECT_STORE_BYTES = 200 * 2**20  # trials pass small results; Ray's default (30% of RAM) would reserve GBs of /dev/shm


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ConfigError("--backend ray needs the ray package: pip install 'simassembly[ray]'") from None
    return ray


def check_address_reachable(address: str, timeout_s: float = 5.0) -> None:
    """``HOST:PORT`` (or ``ray://HOST:PORT``) must accept a TCP connection within ``timeout_s`` [s]:
    ray.init would otherwise retry an unreachable head for minutes. ``auto`` is left to Ray."""
    if address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"--address {address!r}: give HOST:PORT (e.g. 10.0.0.5:6379), ray://HOST:PORT, or 'auto'")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise ConfigError(f"--address {address}: no Ray head answers there ({exc}); start one with "
                          f"`ray start --head --port {port}` or give the right address") from None


def local_cpus() -> int:
    """The CPUs this process may run on (its affinity mask; ``os.cpu_count()`` where there is none)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class _TrialActor:
    """One Ray worker process: the body of the actor class (made a Ray actor in :class:`RayPool`)."""

    def __init__(self) -> None:
        warm_up()

    def describe(self) -> dict:
        return {"digest": package_digest(), "host": socket.gethostname(), "pid": os.getpid()}

    def run(self, job: TrialJob) -> TrialResult:
        return run_job(job, _WORKER_POLICIES)


class RayPool:
    """``workers`` Ray actors (default: one per CPU of the cluster), on a local instance or the cluster at ``address``.

    Raises :class:`ConfigError` when ray is missing, the cluster cannot be reached, it has fewer CPUs
    than ``workers`` asks, or its nodes run another simassembly than this process.
    """

    def __init__(self, workers: int | None = None, address: str | None = None):
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_RAY_WORKERS):
            raise ConfigError(f"workers {workers!r}: must be an integer in 1..{MAX_RAY_WORKERS}")
        if address is not None and (not isinstance(address, str) or not address.strip()):
            raise ConfigError(f"--address {address!r}: give HOST:PORT of a Ray head node, or 'auto'")
        if address is None and workers is not None and workers > local_cpus():
            # ray.init(num_cpus=N) believes any N: 99 actors on 2 cores would start 99 processes and stall
            raise ConfigError(f"--workers {workers}: a local Ray instance runs one worker per CPU, and this machine has "
                              f"{local_cpus()}; ask for 1..{local_cpus()}, or join a cluster with --address")
        ray = self._ray = _import_ray()
        mine = package_digest()  # before the actors start: the code this process imported, not an edit made since
        if address is not None:
            check_address_reachable(address)
        self.address = address
        env = {k: os.environ[k] for k in _FORWARDED_ENV if k in os.environ}
        if address is not None:
            env.pop("SIMASSEMBLY_CACHE", None)  # a path on this machine: other nodes keep their own cache
        init = dict(include_dashboard=False, log_to_driver=True, configure_logging=True, logging_level="ERROR",
                    runtime_env={"env_vars": env} if env else None)
        try:
            if address is None:
                ray.init(num_cpus=workers or local_cpus(), object_store_memory=_OBJECT_STORE_BYTES, **init)
            else:
                ray.init(address=address, **init)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ConfigError(f"--address {address}: cannot join a Ray cluster there ({type(exc).__name__}: {exc})"
                              if address else f"cannot start a local Ray instance ({type(exc).__name__}: {exc})") from None
        try:
            cpus = int(ray.cluster_resources().get("CPU", 0))
            if workers is None:
                workers = max(cpus, 1)
            elif workers > cpus:
                raise ConfigError(f"--workers {workers}: the Ray cluster has {cpus} CPUs; ask for at most {cpus}")
            self.workers = workers
            actor_cls = ray.remote(num_cpus=1, max_restarts=0)(_TrialActor)
            self._actors = [actor_cls.remote() for _ in range(workers)]
            for info in ray.get([a.describe.remote() for a in self._actors]):
                if info["digest"] != mine:
                    raise ConfigError(f"Ray worker on {info['host']} runs another simassembly (package digest "
                                      f"{info['digest'][:12]} vs this process's {mine[:12]}): install the same version on every node")
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> RayPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run(self, jobs: Iterable[TrialJob], on_result: Callable[[TrialJob, TrialResult], None]) -> None:
        """As ``LocalPool.run``: each actor keeps two trials queued; results reach ``on_result`` as they end."""
        ray = self._ray
        it = iter(jobs)
        pending: dict = {}  # object ref -> (job, actor)

        def submit(actor, n: int) -> None:
            for job in itertools.islice(it, n):
                pending[actor.run.remote(job)] = (job, actor)

        try:
            for actor in self._actors:
                submit(actor, 2)
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    job, actor = pending.pop(ref)
                    try:
                        r = ray.get(ref)
                    except ray.exceptions.RayActorError as exc:
                        lost = sorted(j.seed for j in [job, *(j for j, _ in pending.values())])
                        raise WorkerDiedError(f"a Ray worker died ({type(exc).__name__}); trials of seeds {lost} "
                                              "did not finish") from None
                    except ray.exceptions.RayTaskError as exc:
                        cause = getattr(exc, "cause", None)
                        if isinstance(cause, InfrastructureError):  # the renderer or disk failed on a worker
                            raise cause from None
                        raise
                    on_result(job, r)
                    submit(actor, 1)
        except BaseException:
            self._kill_actors()
            raise

    def _kill_actors(self) -> None:
        for actor in getattr(self, "_actors", []):
            try:
                self._ray.kill(actor)
            except Exception:  # already gone
                pass
        self._actors = []

    def close(self) -> None:
        """Kill the actors and disconnect; a local instance this pool started is stopped."""
        self._kill_actors()
        try:
            self._ray.shutdown()
        except Exception as exc:  # shutting down must not hide the run's own outcome
            print(f"warning: ray.shutdown failed: {type(exc).__name__}: {exc}", file=sys.stderr)
