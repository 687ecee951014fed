"""What strangers cost a policy server: its memory for one large frame sent before any hello, and for many
connections that never say hello, held open.

    python -m simassembly.bench_serve                      # twobytwo served for bread, 4 MiB frame, 100 x 60 s
    python -m simassembly.bench_serve --connections 100 --hold-s 60 --frame-mib 4

It starts ``python -m simassembly.serve`` in a subprocess on a free loopback port and reads the server's
``VmRSS`` / ``VmHWM`` (peak) from ``/proc``. The frame is a msgpack array of empty maps, the cheapest bytes
to send and the dearest to unpack (each byte a Python dict). Printed, not asserted; Linux only.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import socket
import subprocess
import sys
import time

from .errors import ConfigError


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _memory_mb(pid: int) -> tuple[float, float]:
    """(VmRSS, VmHWM) of ``pid`` [MB]."""
    fields = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                fields[key] = int(value.split()[0]) / 1024.0
    return fields["VmRSS"], fields["VmHWM"]


def _open_connections(pid: int) -> int:
    """TCP sockets the server holds (its listening one included)."""
    n = 0
    for fd in os.listdir(f"/proc/{pid}/fd"):
        with contextlib.suppress(OSError):
            if os.readlink(f"/proc/{pid}/fd/{fd}").startswith("socket:"):
                n += 1
    return n


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m simassembly.bench_serve", description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", default="twobytwo", help="the policy to serve [twobytwo]")
    p.add_argument("--task", default="bread", help="its task, built before listening [bread]")
    p.add_argument("--frame-mib", type=float, default=4.0, help="the pre-hello frame's size [MiB] [4]")
    p.add_argument("--connections", type=int, default=100, help="idle connections to open [100]")
    p.add_argument("--hold-s", type=float, default=60.0, help="how long to hold them [s] [60]")
    a = p.parse_args(argv)
    try:
        if not 0 < a.frame_mib <= 64:
            raise ConfigError(f"--frame-mib {a.frame_mib}: must be in (0, 64]")
        if not 1 <= a.connections <= 1000:
            raise ConfigError(f"--connections {a.connections}: must be in 1..1000")
        if not 0 <= a.hold_s <= 3600:
            raise ConfigError(f"--hold-s {a.hold_s}: must be in 0..3600")
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    import msgpack
    from websockets.sync.client import connect

    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "simassembly.serve", "--policy", a.policy, "--task", a.task,
                             "--port", str(port)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = proc.stdout.readline()
        if "listening" not in line:
            print(f"error: the server did not start: {line!r}", file=sys.stderr)
            return 1
        url = f"ws://127.0.0.1:{port}"
        rss0, _ = _memory_mb(proc.pid)
        print(f"server pid {proc.pid} ({a.policy} for {a.task}): {rss0:.0f} MB resident at rest")

        n = int(a.frame_mib * 2**20)
        frame = msgpack.packb([{}] * (n - 5))  # 5 bytes of array header, one byte per empty map
        with connect(url, compression=None, proxy=None, max_size=None, open_timeout=10) as ws:
            ws.send(frame)
            try:
                ws.recv(timeout=30)
                answer = "answered"
            except Exception as exc:  # the fixed server closes the connection: "message too big"
                answer = f"closed ({type(exc).__name__})"
        time.sleep(0.5)
        rss1, peak1 = _memory_mb(proc.pid)
        print(f"{len(frame) / 2**20:.1f} MiB frame before hello: {answer}; peak {peak1:.0f} MB (+{peak1 - rss0:.0f} MB), "
              f"{rss1:.0f} MB resident after")

        held, refused = [], 0
        with contextlib.ExitStack() as stack:
            for _ in range(a.connections):
                try:
                    held.append(stack.enter_context(connect(url, compression=None, proxy=None, open_timeout=10)))
                except Exception:
                    refused += 1
            time.sleep(1.0)
            rss2, _ = _memory_mb(proc.pid)
            socks2 = _open_connections(proc.pid)
            time.sleep(max(a.hold_s - 1.0, 0.0))
            rss3, _ = _memory_mb(proc.pid)
            socks3 = _open_connections(proc.pid)
            alive = 0
            for ws in held:
                try:
                    ws.ping().wait(2)
                    alive += 1
                except Exception:
                    pass
        print(f"{a.connections} connections that never say hello: {len(held)} accepted, {refused} turned away; after 1 s the "
              f"server holds {socks2} sockets, {rss2:.0f} MB (+{rss2 - rss1:.0f} MB); after {a.hold_s:g} s {socks3} sockets, "
              f"{rss3:.0f} MB (+{rss3 - rss1:.0f} MB), {alive} still open")
        with connect(url, compression=None, proxy=None, open_timeout=10) as ws:  # still serving?
            ws.send(msgpack.packb({"type": "hello", "protocol": 1, "task": a.task}))
            reply = msgpack.unpackb(ws.recv(timeout=30))
        print(f"a client after all that: {reply.get('type')}")
        return 0
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        proc.stdout.close()


if __name__ == "__main__":
    sys.exit(main())
