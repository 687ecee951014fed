"""The policy server: serve one policy to ``--policy remote://HOST:PORT`` runs (docs/guides/serving.md).

    python -m simassembly.serve --policy twobytwo [--port 8765] [--policy-opt KEY=VALUE ...] [--task NAME ...]
        [--host 127.0.0.1] [--allow-remote --token TOKEN] [--verbose]

The policy is built with ``make_policy(POLICY, task=<the client's task>, options=...)``, once per
task (a learned policy loads that task's checkpoint) and shared by every connection for it.
``--task`` builds those tasks' policies before listening, so a missing checkpoint fails here and
not at a client's first trial. The oracles cannot be served: a served policy never sees ground
truth. The server listens on loopback unless ``--allow-remote`` and a shared token (``--token``, or
``$SIMASSEMBLY_POLICY_TOKEN``, which ``ps`` does not show) are given; a client without that token is
refused. Once listening it prints one line to stdout::

    simassembly.serve listening host=127.0.0.1 port=8765 policy=twobytwo protocol=1

Ctrl-C or SIGTERM stops it (a running predict finishes first) and it exits 0. Bad input exits 2
naming the value and the valid choices; a port it cannot bind exits 1.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from collections.abc import Sequence

from .errors import ConfigError, SimAssemblyError
from .policies import make_policy, parse_policy_options, policy_choices
from .policies.oracle import NoisyOraclePolicy, OraclePolicy
from .policies.protocol import DEFAULT_PORT, PROTOCOL_VERSION, TOKEN_ENV, PolicyServer, ServerConfig
from .policies.registry import REMOTE_SCHEME, PolicyOptions

EXIT_BAD_INPUT, EXIT_FAILED = 2, 1


def build_server(policy: str, options: PolicyOptions = (), config: ServerConfig = ServerConfig(),
                 tasks: Sequence[str] = ()) -> PolicyServer:
    """A :class:`PolicyServer` (not started) for ``policy``, every problem found now a :class:`ConfigError`.

    The spec is checked by building it once, for the first of ``tasks`` or else for no task: an
    unknown name, a bad option or an oracle fails here. A factory that fails only for want of a task
    (a learned policy picks its checkpoint by task) is built per task at each client's hello instead.
    The policies of ``tasks`` are built now.
    """
    if policy.startswith(REMOTE_SCHEME):
        raise ConfigError(f"--policy {policy}: a remote policy cannot be served again; serve the policy itself")

    def factory(task: str | None):
        return make_policy(policy, task=task, options=options)

    server = PolicyServer(factory, config, policy_name=policy)
    probe_task = tasks[0] if tasks else None
    try:
        probe = factory(probe_task)
    except ConfigError as exc:
        if tasks or exc.__cause__ is None:  # the spec or its options are wrong, not the factory short of a task
            raise
        probe = None
    except SimAssemblyError:
        if tasks:
            raise
        probe = None  # e.g. a learned policy without a task has no checkpoint to load
    if probe is not None:
        if probe.uses_ground_truth:
            probe.close()
            raise ConfigError(f"--policy {policy}: it reads the ground truth (an oracle), so it cannot be served; "
                              f"serve a policy that sees only the clouds, e.g. one of: {', '.join(servable_choices())}")
        server.add(probe_task, probe)
    for task in tasks[1:]:
        server.add(task, factory(task))
    return server


def servable_choices() -> list[str]:
    """The policy names ``--policy`` may serve: every name but the oracles'."""
    return [n for n in policy_choices() if n not in (OraclePolicy.name, NoisyOraclePolicy.name)]


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m simassembly.serve",
                                description="Serve a pose policy to simassembly runs (--policy remote://HOST:PORT).")
    p.add_argument("--policy", required=True,
                   help=f"what to serve: one of {', '.join(servable_choices())}, or package.module:Factory")
    p.add_argument("--policy-opt", action="append", default=[], metavar="KEY=VALUE", help="an option of the policy (repeatable)")
    p.add_argument("--task", action="append", default=[], metavar="NAME", help="build this task's policy before listening (repeatable)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on [127.0.0.1]; others need --allow-remote and a token")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port, 1..65535 [{DEFAULT_PORT}]")
    p.add_argument("--allow-remote", action="store_true", help="allow a --host other than loopback (needs a token)")
    p.add_argument("--token", default=None, help=f"shared secret every client must send [${TOKEN_ENV}; prefer it: ps shows flags]")
    p.add_argument("-v", "--verbose", action="store_true", help="log each connection to stderr")
    return p.parse_args(argv)


def config_from(args: argparse.Namespace) -> ServerConfig:
    """The flags as a :class:`ServerConfig`, or :class:`ConfigError` naming the bad value."""
    if not 1 <= args.port <= 65535:
        raise ConfigError(f"--port {args.port}: must be an integer in 1..65535")
    token = args.token if args.token is not None else os.environ.get(TOKEN_ENV) or None
    return ServerConfig(host=args.host, port=args.port, token=token, allow_remote=args.allow_remote)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr,
                        format="%(asctime)s %(name)s: %(message)s")
    try:
        config = config_from(args)
        server = build_server(args.policy, parse_policy_options(args.policy_opt), config, tuple(args.task))
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        host, port = server.start()
    except OSError as exc:
        server.stop()
        print(f"error: cannot listen on {config.host}:{config.port}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_FAILED
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        print(f"simassembly.serve listening host={host} port={port} policy={args.policy} protocol={PROTOCOL_VERSION}", flush=True)
        while not stop.wait(0.5):  # a timed wait, so the signal handler runs promptly on every platform
            pass
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        server.stop()
    print("simassembly.serve stopped", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
