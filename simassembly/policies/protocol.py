"""The policy server's wire protocol, and the server that speaks it (docs/guides/serving.md).

A model with its own environment or GPU runs ``python -m simassembly.serve``; the suite reaches it as
``--policy remote://HOST:PORT`` (:mod:`.remote`). Why WebSockets carrying msgpack:

* one small, well-kept dependency for each half (``websockets``, ``msgpack``), neither with dependencies of its own;
* a trial is strict request/response on one long-lived connection: WebSocket frames give message
  boundaries for free, the synchronous API puts a timeout on every receive, and keep-alive pings
  notice a dead peer;
* it is HTTP at the start, so it passes proxies, SSH tunnels and port forwarders unchanged;
* msgpack carries binary natively: a float64 array travels as its raw little-endian bytes, copied
  once into the message when packed and once out of it when unpacked, with no text encoding.

Every message is one binary frame holding a msgpack map with a ``"type"``. Arrays are encoded
explicitly as ``{"dtype": "<f8" | "<f4", "shape": [...], "data": bytes}`` and decoded strictly (see
:func:`decode_array`). Keys a message does not define are ignored; a change that breaks a reader
bumps :data:`PROTOCOL_VERSION`. The messages, client -> server and the server's reply:

* ``hello`` {protocol, client, client_version, task, token} -> ``welcome`` {protocol, policy,
  fingerprint, server, server_version}, or ``error``. Before it, anything else gets an ``error``.
* ``reseed`` {seed} -> ``ok``, or ``error``.
* ``predict`` {id, cloud_a, cloud_b: (N, 3) world-frame points [m]} -> ``prediction`` {id, m_a, m_b:
  4x4 float64, compute_s: the policy's own time [s]}, or ``error``.

``error`` is ``{code, message, protocol}``, plus ``id`` when it answers a predict and ``error_type``
when the policy raised; the codes are :data:`ERROR_CODES`. A version mismatch, a bad token and a policy that cannot be built
for the task end the connection after the reply; a malformed or unknown message gets an ``error``
and the connection goes on. Nothing a client sends can stop the server.
"""

from __future__ import annotations

import hmac
import ipaddress
import itertools
import logging
import math
import re
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np
from websockets.exceptions import ConnectionClosed
from websockets.sync.server import Server, ServerConnection, serve

from .. import __version__
from ..errors import ConfigError, PolicyError
from .base import Policy, PosePrediction
from .boundary import GuardedPolicy

PROTOCOL_VERSION = 1
MAX_MESSAGE_BYTES = 64 * 2**20  # one frame; two clouds of MAX_POINTS float64 points fit with room
MAX_HELLO_BYTES = 64 * 2**10  # one frame before a welcome: a hello is a few hundred bytes, a stranger gets no more
HELLO_TIMEOUT_S = 10.0  # [s] a connection that has not said hello by then is closed
MAX_CONNECTIONS = 32  # open at once; one more is turned away at the HTTP handshake (503)
MAX_POINTS = 1_000_000  # per cloud
MAX_TEXT = 1024  # characters of any string field (names, versions, token, messages are cut)
TOKEN_ENV = "SIMASSEMBLY_POLICY_TOKEN"
DEFAULT_PORT = 8765
SERVER_NAME = "simassembly.serve"
_DTYPES = {"<f8": np.dtype("<f8"), "<f4": np.dtype("<f4")}
_TASK = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_-]{0,63}$")  # a task file's stem; never a path (it picks a checkpoint file)

#: ``error`` codes: what went wrong, for a client to react to without parsing the message.
ERROR_CODES = (
    "version_mismatch",    # hello's protocol is not the server's (the message names both)
    "unauthorized",        # missing or wrong token
    "policy_unavailable",  # the policy cannot be built for the task, or reads ground truth
    "handshake_required",  # reseed/predict before hello
    "bad_message",         # not msgpack, not a map, unknown type, a missing or malformed field
    "policy_error",        # the policy raised in reseed or predict
    "internal_error",      # a bug in the server; the connection goes on
    "hello_timeout",       # no hello within the server's hello_timeout_s
)
CLOSING_CODES = frozenset({"version_mismatch", "unauthorized", "policy_unavailable", "hello_timeout"})

log = logging.getLogger("simassembly.serve")


class ProtocolError(PolicyError):
    """A message is not what the protocol allows (bad encoding, missing field, wrong shape)."""


# ----------------------------------------------------------------------------- encoding
def encode_array(a: np.ndarray) -> dict[str, Any]:
    """``a`` as ``{"dtype": "<f8", "shape": [...], "data": bytes}``: little-endian float64, C order."""
    a = np.ascontiguousarray(a, dtype="<f8")
    return {"dtype": "<f8", "shape": list(a.shape), "data": memoryview(a).cast("B")}  # packed straight from the buffer


def decode_array(obj: object, what: str, *, shape: tuple[int | None, ...], finite: bool = True) -> np.ndarray:
    """An encoded array as a writable float64 array, or :class:`ProtocolError` saying what is wrong.

    ``shape`` is the expected shape, ``None`` for a free dimension; the declared shape must match it
    and the byte count. ``finite``: NaN or Inf is an error too.
    """
    if not isinstance(obj, Mapping) or set(obj) != {"dtype", "shape", "data"}:
        raise ProtocolError(f"{what}: expected an array {{dtype, shape, data}}, got {_describe(obj)}")
    dtype, dims, data = obj["dtype"], obj["shape"], obj["data"]
    if dtype not in _DTYPES:
        raise ProtocolError(f"{what}: dtype {dtype!r}; expected one of {', '.join(_DTYPES)}")
    if not isinstance(dims, list | tuple) or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in dims):
        raise ProtocolError(f"{what}: shape {dims!r} is not a list of non-negative integers")
    if len(dims) != len(shape) or any(e is not None and d != e for d, e in zip(dims, shape, strict=False)):
        want = "(" + ", ".join("N" if e is None else str(e) for e in shape) + ")"
        raise ProtocolError(f"{what}: shape {tuple(dims)}, expected {want}")
    if not isinstance(data, bytes | bytearray):
        raise ProtocolError(f"{what}: data is {_describe(data)}, expected bytes")
    itemsize = _DTYPES[dtype].itemsize
    if len(data) != math.prod(dims) * itemsize:
        raise ProtocolError(f"{what}: {len(data)} bytes of data for shape {tuple(dims)} of {dtype} ({math.prod(dims) * itemsize} expected)")
    a = np.frombuffer(data, dtype=_DTYPES[dtype]).reshape(dims).astype(np.float64)  # the one copy, writable
    if finite and not np.all(np.isfinite(a)):
        raise ProtocolError(f"{what} holds NaN or Inf")
    return a


def pack(msg: Mapping[str, Any]) -> bytes:
    """One message as a msgpack frame."""
    return msgpack.packb(msg, use_bin_type=True)


def unpack(frame: object) -> dict[str, Any]:
    """One frame as a message (a map with a string ``"type"``), or :class:`ProtocolError`."""
    if isinstance(frame, str):
        raise ProtocolError("a text frame; messages are binary msgpack frames")
    try:
        msg = msgpack.unpackb(frame, raw=False)
    except Exception as exc:  # msgpack raises several unrelated types for garbage
        raise ProtocolError(f"not a msgpack message ({type(exc).__name__}: {exc})") from None
    if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
        raise ProtocolError(f"a message must be a map with a string 'type', got {_describe(msg)}")
    return msg


def _describe(obj: object) -> str:
    return type(obj).__name__ if not isinstance(obj, dict) else f"a map with keys {sorted(map(str, obj))[:8]}"


def field_of(msg: Mapping[str, Any], key: str, kind: type | tuple[type, ...], *, optional: bool = False) -> Any:
    """``msg[key]`` checked against ``kind`` (a bool is never an int); strings are capped at :data:`MAX_TEXT`."""
    value = msg.get(key)
    if value is None and optional:
        return None
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
        raise ProtocolError(f"{msg.get('type')}: field {key!r} is {_describe(value)}, expected {' or '.join(k.__name__ for k in kinds)}")
    if isinstance(value, str) and len(value) > MAX_TEXT:
        raise ProtocolError(f"{msg.get('type')}: field {key!r} is longer than {MAX_TEXT} characters")
    return value


def error_message(code: str, message: str, **extra: Any) -> dict[str, Any]:
    """An ``error`` reply; it always carries the sender's protocol version."""
    return {"type": "error", "code": code, "message": message[:MAX_TEXT], "protocol": PROTOCOL_VERSION, **extra}


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1)."""
    if host.strip("[]").lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


# ----------------------------------------------------------------------------- server
@dataclass(frozen=True)
class ServerConfig:
    """Where and how a :class:`PolicyServer` listens.

    ``host``: the address to bind; anything but loopback needs ``allow_remote`` and a ``token``.
    ``port``: 0 lets the system choose (tests); :attr:`PolicyServer.address` tells which.
    ``token``: the shared secret every client's hello must carry, compared in constant time; ``None``
    admits any client, allowed on loopback only. ``protocol_version`` is :data:`PROTOCOL_VERSION`
    except in tests of version skew.
    """

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    token: str | None = None
    allow_remote: bool = False
    max_points: int = MAX_POINTS
    protocol_version: int = PROTOCOL_VERSION
    max_connections: int = MAX_CONNECTIONS
    hello_timeout_s: float = HELLO_TIMEOUT_S  # [s]

    def __post_init__(self) -> None:
        if isinstance(self.port, bool) or not isinstance(self.port, int) or not 0 <= self.port <= 65535:
            raise ConfigError(f"port {self.port!r}: must be an integer in 1..65535")
        if self.token is not None and (not self.token or len(self.token) > MAX_TEXT):
            raise ConfigError(f"token: must be 1..{MAX_TEXT} characters")
        if not is_loopback(self.host) and not (self.allow_remote and self.token):
            raise ConfigError(f"--host {self.host}: not a loopback address; serving beyond this machine needs --allow-remote "
                              f"and a shared --token TOKEN (or ${TOKEN_ENV}); without them use 127.0.0.1 (the default)")
        if not 1 <= self.max_points <= MAX_POINTS:
            raise ConfigError(f"max_points {self.max_points}: must be in 1..{MAX_POINTS}")
        n = self.max_connections
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 4096:
            raise ConfigError(f"max_connections {n!r}: must be an integer in 1..4096")
        t = self.hello_timeout_s
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not (math.isfinite(t) and 0 < t <= 3600):
            raise ConfigError(f"hello_timeout_s {t!r}: must be seconds in (0, 3600]")


PolicyFactory = Callable[[str | None], Policy]  # task name (or None) -> a policy for it


@dataclass
class _Served:
    """One task's policy and the lock that gives it to one request at a time."""

    policy: Policy
    lock: threading.Lock = field(default_factory=threading.Lock)
    holder: tuple[int, int] | None = None  # (session, reseed count) whose seed the policy's state follows
    parked: dict[tuple[int, int], dict] = field(default_factory=dict)  # holder -> its random streams, while another holds it

    def hand_to(self, holder: tuple[int, int], seed: int | None) -> None:
        """Give the policy to ``holder`` (under :attr:`lock`): the one holding it parks its random streams, and
        ``holder`` gets back its own where it left them (or, new since its reseed, a reseed to ``seed``). So each
        connection draws the stream it would draw in process, however the clients interleave."""
        if self.holder == holder:
            return
        if self.holder is not None:
            self.parked[self.holder] = random_streams(self.policy)
        streams = self.parked.pop(holder, None)
        if streams:
            restore_random_streams(self.policy, streams)
        elif seed is not None:
            self.policy.reseed(seed)
        self.holder = holder

    def forget(self, session_id: int) -> None:
        """Drop a closed connection's parked streams."""
        with self.lock:
            for key in [k for k in self.parked if k[0] == session_id]:
                del self.parked[key]
            if self.holder is not None and self.holder[0] == session_id:
                self.holder = None


def random_streams(policy: Policy) -> dict[str, object]:
    """The state of every random generator a policy keeps as an attribute (numpy ``Generator``, ``random.Random``,
    ``torch.Generator``), by attribute name: what :meth:`_Served.hand_to` parks. A policy drawing from a global
    generator has none to park; a server with one client at a time serves it as in process all the same."""
    import random

    while isinstance(policy, GuardedPolicy):  # an outside policy's generators are its own, behind the boundary
        policy = policy.inner
    out: dict[str, object] = {}
    for name, value in vars(policy).items():
        if isinstance(value, np.random.Generator):
            out[name] = ("numpy", value.bit_generator.state)
        elif isinstance(value, random.Random):
            out[name] = ("random", value.getstate())
        elif type(value).__module__ == "torch" and type(value).__name__ == "Generator":
            out[name] = ("torch", value.get_state())
    return out


def restore_random_streams(policy: Policy, streams: Mapping[str, object]) -> None:
    while isinstance(policy, GuardedPolicy):
        policy = policy.inner
    for name, (kind, state) in streams.items():  # type: ignore[misc]
        gen = getattr(policy, name)
        if kind == "numpy":
            gen.bit_generator.state = state
        elif kind == "random":
            gen.setstate(state)
        else:
            gen.set_state(state)


@dataclass
class _Session:
    """One connection's state."""

    id: int
    served: _Served | None = None
    seed: int | None = None
    reseeds: int = 0


class PolicyServer:
    """Serves ``factory``'s policies over :mod:`this protocol <simassembly.policies.protocol>`.

    ``factory(task)`` is called once per task, at the first client's hello for it; the policy is cached
    and shared by every connection for that task, one request at a time (a lock). A policy that claims
    ``uses_ground_truth`` is refused: a served policy never sees the true poses. Connections run in
    threads, any number at once. ``policy_name`` is what the ``welcome`` calls the policy.

    Seeds: each connection's last ``reseed`` is remembered, and the shared policy is reseeded again
    before a predict when another connection reseeded it in between, so ``reseed`` then ``predict``
    gives what it gives in process, whatever other clients do.

    Use ``with PolicyServer(...) as server:`` (or :meth:`start` / :meth:`stop`); :attr:`address` is
    ``(host, port)`` once started.
    """

    def __init__(self, factory: PolicyFactory, config: ServerConfig = ServerConfig(), policy_name: str = "policy") -> None:
        self.factory, self.config, self.policy_name = factory, config, str(policy_name)
        self._served: dict[str | None, _Served] = {}
        self._build_lock = threading.Lock()  # building loads checkpoints: once per task, not once per connection
        self._ids = itertools.count(1)
        self._open = 0  # connections past the HTTP handshake, not yet closed
        self._open_lock = threading.Lock()
        self._server: Server | None = None
        self._thread: threading.Thread | None = None

    # -- lifecycle
    def add(self, task: str | None, policy: Policy) -> None:
        """Serve an already-built ``policy`` for ``task`` (the front end's start-up checks build some)."""
        if policy.uses_ground_truth:
            raise ConfigError(f"policy {self.policy_name!r} reads the ground truth (an oracle): it cannot be served")
        with self._build_lock:
            self._served[task] = _Served(policy)

    def start(self) -> tuple[str, int]:
        """Bind and serve in a background thread; returns the bound ``(host, port)``. OSError if the port is taken."""
        if self._server is not None:
            raise RuntimeError("server already started")
        # every connection starts with the small frame limit: a stranger's first frame is read in full before the
        # hello can be checked, so it may not be large; a welcome raises the limit for that connection
        self._server = serve(self._handle, self.config.host, self.config.port, max_size=MAX_HELLO_BYTES,
                             process_request=self._admit,
                             compression=None,  # float bytes barely compress; deflate would only add latency
                             origins=[None],  # browsers always send Origin: no web page may drive the policy
                             server_header=f"{SERVER_NAME}/{__version__}", logger=logging.getLogger("websockets.server"))
        self._thread = threading.Thread(target=self._server.serve_forever, name="policy-server", daemon=True)
        self._thread.start()
        return self.address

    @property
    def address(self) -> tuple[str, int]:
        if self._server is None:
            raise RuntimeError("server not started")
        host, port = self._server.socket.getsockname()[:2]
        return host, port

    def stop(self) -> None:
        """Stop listening, close every connection (a running predict finishes first), close the policies."""
        if self._server is not None:
            self._server.shutdown()
            if self._thread is not None:
                self._thread.join(timeout=10)
            self._server = self._thread = None
        with self._build_lock:
            served, self._served = list(self._served.values()), {}
        for s in served:
            try:
                s.policy.close()
            except Exception:  # one policy's close must not keep the others open
                log.exception("closing policy %s", self.policy_name)

    def __enter__(self) -> PolicyServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- one connection
    def _admit(self, conn: ServerConnection, request):
        """The HTTP handshake's check: past :attr:`ServerConfig.max_connections` open connections, a 503."""
        if self._open >= self.config.max_connections:
            log.info("%s: turned away, %d connections open", conn.remote_address, self._open)
            return conn.respond(503, f"{SERVER_NAME}: {self._open} connections open, the most it serves at once\n")
        return None

    def _handle(self, conn: ServerConnection) -> None:
        session = _Session(next(self._ids))
        peer = conn.remote_address
        with self._open_lock:
            self._open += 1
            over = self._open > self.config.max_connections  # handshakes in flight together can pass the 503 check
        try:
            if over:
                conn.close(1013, f"{self.config.max_connections} connections open, the most this server serves at once")
                return
            deadline = time.monotonic() + self.config.hello_timeout_s
            while True:
                if session.served is None:
                    left = deadline - time.monotonic()
                    try:
                        frame = conn.recv(timeout=max(left, 0.0))
                    except TimeoutError:
                        reply = error_message("hello_timeout", f"no hello within {self.config.hello_timeout_s:g} s")
                        conn.send(pack(reply))
                        log.info("%s: %s", peer, reply["message"])
                        conn.close()
                        return
                else:
                    frame = conn.recv()
                reply = self._reply(session, frame)
                if reply["type"] == "welcome":  # before the reply goes out: the client's next frame may be large
                    conn.protocol.max_message_size = MAX_MESSAGE_BYTES
                conn.send(pack(reply))
                if reply["type"] == "error" and reply["code"] in CLOSING_CODES:
                    log.info("%s: %s", peer, reply["message"])
                    conn.close()
                    return
        except ConnectionClosed:
            pass  # the client went away: the policy stays for the next one
        finally:
            with self._open_lock:
                self._open -= 1
            if session.served is not None:
                session.served.forget(session.id)

    def _reply(self, session: _Session, frame: object) -> dict[str, Any]:
        rid = None
        try:
            msg = unpack(frame)
            kind = msg["type"]
            if kind == "hello":
                return self._hello(session, msg)
            if kind not in ("reseed", "predict"):
                return error_message("bad_message", f"unknown message type {kind!r}; expected hello, reseed or predict")
            if kind == "predict":
                rid = field_of(msg, "id", int)
            if session.served is None:
                return error_message("handshake_required", f"{kind} before hello", **({"id": rid} if rid is not None else {}))
            return self._reseed(session, msg) if kind == "reseed" else self._predict(session, msg, rid)
        except ProtocolError as exc:
            return error_message("bad_message", str(exc), **({"id": rid} if rid is not None else {}))
        except Exception as exc:  # a server bug ends this request, never the server
            log.exception("internal error")
            return error_message("internal_error", f"{type(exc).__name__}: {exc}", **({"id": rid} if rid is not None else {}))

    def _hello(self, session: _Session, msg: Mapping[str, Any]) -> dict[str, Any]:
        version = self.config.protocol_version
        theirs = field_of(msg, "protocol", int)  # first, so any future hello still learns the version
        if theirs != version:
            return error_message("version_mismatch", f"server speaks protocol v{version}, the client v{theirs}", protocol=version)
        token = field_of(msg, "token", str, optional=True)
        if self.config.token is not None and not hmac.compare_digest((token or "").encode(), self.config.token.encode()):
            return error_message("unauthorized", "missing or wrong token" if token else f"this server needs a token (${TOKEN_ENV})",
                                 protocol=version)
        if session.served is not None:
            return error_message("bad_message", "hello twice on one connection", protocol=version)
        task = field_of(msg, "task", str, optional=True)
        client = (field_of(msg, "client", str, optional=True), field_of(msg, "client_version", str, optional=True))
        if task is not None and not _TASK.match(task):
            return error_message("policy_unavailable", f"task {task!r} is not a task name", protocol=version)
        try:
            served = self._served_for(task)
        except Exception as exc:  # a missing checkpoint, a bad option, an oracle: the client must hear why
            return error_message("policy_unavailable", f"policy {self.policy_name!r} for task {task!r}: {exc}", protocol=version)
        session.served = served
        log.info("client %s %s: task %r", *client, task)
        return {"type": "welcome", "protocol": version, "policy": self.policy_name, "fingerprint": served.policy.fingerprint,
                "server": SERVER_NAME, "server_version": __version__}

    def _served_for(self, task: str | None) -> _Served:
        with self._build_lock:
            if task not in self._served:
                policy = self.factory(task)
                if not isinstance(policy, Policy):
                    raise ConfigError(f"the factory returned a {type(policy).__name__}, not a Policy")
                if policy.uses_ground_truth:
                    policy.close()
                    raise ConfigError("it reads the ground truth (an oracle): it cannot be served")
                self._served[task] = _Served(policy)
            return self._served[task]

    def _reseed(self, session: _Session, msg: Mapping[str, Any]) -> dict[str, Any]:
        seed = field_of(msg, "seed", int)
        served = session.served
        assert served is not None
        session.seed, session.reseeds = seed, session.reseeds + 1
        with served.lock:
            try:
                if served.holder is not None and served.holder[0] != session.id:
                    served.parked[served.holder] = random_streams(served.policy)  # the other client's, kept
                served.policy.reseed(seed)
            except Exception as exc:
                served.holder = None
                return error_message("policy_error", f"{type(exc).__name__}: {exc} (in reseed({seed}))", error_type=type(exc).__name__)
            served.holder = (session.id, session.reseeds)
        return {"type": "ok"}

    def _predict(self, session: _Session, msg: Mapping[str, Any], rid: int) -> dict[str, Any]:
        n = self.config.max_points
        clouds = [decode_array(msg.get(k), k, shape=(None, 3)) for k in ("cloud_a", "cloud_b")]
        for k, c in zip(("cloud_a", "cloud_b"), clouds, strict=True):
            if not 1 <= len(c) <= n:
                raise ProtocolError(f"{k}: {len(c)} points; this server takes 1..{n} per cloud")
        served = session.served
        assert served is not None
        with served.lock:
            try:
                served.hand_to((session.id, session.reseeds), session.seed)  # this connection's own random streams
                t0 = time.perf_counter()
                pred = served.policy.predict(*clouds)
                compute_s = time.perf_counter() - t0
            except Exception as exc:  # PolicyError from PosePrediction (NaN, shear) or the model's own failure
                return error_message("policy_error", f"{type(exc).__name__}: {exc}", id=rid, error_type=type(exc).__name__)
        if not isinstance(pred, PosePrediction):
            return error_message("policy_error", f"predict returned a {type(pred).__name__}, not a PosePrediction", id=rid,
                                 error_type="TypeError")
        return {"type": "prediction", "id": rid, "m_a": encode_array(pred.m_a), "m_b": encode_array(pred.m_b), "compute_s": compute_s}
