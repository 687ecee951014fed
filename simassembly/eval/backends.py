"""Choosing where a command's trials run: ``--backend local`` (processes on this machine) or ``ray``.

Front ends call :func:`check_backend` with the rest of their argument checks (bad values exit 2
before any work), then :func:`open_pool` once, and hand the pool to every ``execute_jobs`` call
of the command (docs/guides/ray.md, "Pools").
"""

from __future__ import annotations

import importlib.util

from ..errors import ConfigError, UnknownNameError
from .runner import MAX_WORKERS, LocalPool, TrialPool

BACKENDS = ("local", "ray")


def add_backend_arguments(parser, default_workers: int | None) -> None:
    """``--workers``, ``--backend`` and ``--address``, worded the same in every front end."""
    parser.add_argument("--workers", type=int, default=default_workers,
                        help=f"trials in N processes, 1..{MAX_WORKERS} [{default_workers or 1}; with --backend ray: "
                             "every CPU of the cluster]")
    parser.add_argument("--backend", default="local", help=f"where trials run, one of {', '.join(BACKENDS)} [local]")
    parser.add_argument("--address", default=None, metavar="HOST:PORT",
                        help="--backend ray: join the running Ray cluster there ('auto': the one this machine belongs to) "
                             "[start a local Ray instance for the command]")


def check_backend(backend: str, workers: int | None, address: str | None) -> None:
    """Raise :class:`ConfigError` naming the bad value: an unknown backend, ``address`` without ray,
    a worker count out of range, or ``ray`` when it is not installed."""
    if backend not in BACKENDS:
        raise UnknownNameError("--backend", backend, BACKENDS)
    if address is not None and backend != "ray":
        raise ConfigError(f"--address {address}: joins a Ray cluster, so it needs --backend ray (got --backend {backend})")
    if backend == "local":
        if workers is not None and not 1 <= workers <= MAX_WORKERS:
            raise ConfigError(f"--workers {workers}: must be an integer in 1..{MAX_WORKERS}")
        return
    from .ray_backend import MAX_RAY_WORKERS, check_address_reachable

    if workers is not None and not 1 <= workers <= MAX_RAY_WORKERS:
        raise ConfigError(f"--workers {workers}: must be an integer in 1..{MAX_RAY_WORKERS} (default: every CPU of the cluster)")
    if address is not None and not address.strip():
        raise ConfigError("--address '': give HOST:PORT of a Ray head node, or 'auto'")
    if importlib.util.find_spec("ray") is None:
        raise ConfigError("--backend ray needs the ray package: pip install 'simassembly[ray]'")
    if address is not None:
        check_address_reachable(address)


def open_pool(backend: str = "local", workers: int | None = None, address: str | None = None) -> TrialPool:
    """The pool the command's trials run on. ``workers`` None: 1 locally, every CPU of a Ray cluster."""
    check_backend(backend, workers, address)
    if backend == "local":
        return LocalPool(workers or 1)
    from .ray_backend import RayPool

    return RayPool(workers, address)
