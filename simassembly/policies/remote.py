"""A policy served by another process or machine: ``--policy remote://HOST:PORT`` (docs/guides/serving.md).

The model runs in its own environment behind ``python -m simassembly.serve`` and
:class:`RemotePolicy` forwards ``reseed`` and ``predict`` to it over :mod:`.protocol`. Making one
connects and handshakes, so a wrong address, a version skew, a refused token or a policy the
server cannot build for the task fails before any trial, as :class:`ConfigError`. In a run, a
dropped connection is retried a bounded number of times (reconnect, handshake, the last seed, the
request again); what still fails, a timeout, or a server ``error`` is a :class:`PolicyError`,
which ends that trial as ``policy_error``.

Options (``--policy-opt``, written into results files): ``timeout_s`` per call [s] (60),
``retries`` reconnect attempts per call (2), ``connect_timeout_s`` [s] (10). The token is read from
``$SIMASSEMBLY_POLICY_TOKEN`` only, never an option. It travels in plain text (``ws://``): beyond a
trusted network, reach the server through an SSH tunnel.
"""

from __future__ import annotations

import inspect
import math
import os
import time
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

import numpy as np
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI
from websockets.sync.client import ClientConnection, connect

from .. import __version__
from ..errors import ConfigError, PolicyError
from .base import Policy, PosePrediction
from .protocol import (
    MAX_MESSAGE_BYTES,
    MAX_POINTS,
    PROTOCOL_VERSION,
    TOKEN_ENV,
    ProtocolError,
    decode_array,
    encode_array,
    field_of,
    is_loopback,
    pack,
    unpack,
)

SCHEME = "remote://"
CLIENT_NAME = "simassembly.remote"
MAX_RETRIES = 10
BACKOFF_S = 0.2  # pause before the first reconnect; doubles per attempt, at most BACKOFF_MAX_S
BACKOFF_MAX_S = 2.0
# websockets 17.1 deprecates a connect() outside a with block unless legacy=True; older versions take no such flag
_DIRECT = {"legacy": True} if "legacy" in inspect.signature(connect).parameters else {}


@dataclass(frozen=True)
class RemoteConfig:
    """Where the server is and how long to wait for it.

    ``timeout_s``: per call (reseed, predict), from sending to the reply [s]. ``retries``: reconnect
    attempts per call after a dropped connection, 0..10. ``connect_timeout_s``: for opening the
    connection and the handshake [s]. ``expect_policy``: the policy name the server must report
    (from ``remote://HOST:PORT/NAME``), or ``None`` for any.
    """

    host: str
    port: int
    timeout_s: float = 60.0
    retries: int = 2
    connect_timeout_s: float = 10.0
    expect_policy: str | None = None

    def __post_init__(self) -> None:
        if not self.host:
            raise ConfigError("remote policy: empty host; expected remote://HOST:PORT")
        if isinstance(self.port, bool) or not isinstance(self.port, int) or not 1 <= self.port <= 65535:
            raise ConfigError(f"remote policy: port {self.port!r} must be an integer in 1..65535")
        for name in ("timeout_s", "connect_timeout_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"remote policy option {name}={v!r}: must be a finite number of seconds > 0")
        if isinstance(self.retries, bool) or not isinstance(self.retries, int) or not 0 <= self.retries <= MAX_RETRIES:
            raise ConfigError(f"remote policy option retries={self.retries!r}: must be an integer in 0..{MAX_RETRIES}")

    @property
    def address(self) -> str:
        """``HOST:PORT`` (an IPv6 host in brackets)."""
        return f"[{self.host}]:{self.port}" if ":" in self.host else f"{self.host}:{self.port}"


OPTIONS = ("timeout_s", "retries", "connect_timeout_s")


def parse_spec(spec: str, options: dict[str, Any] | None = None) -> RemoteConfig:
    """``remote://HOST:PORT[/NAME]`` and string options -> :class:`RemoteConfig`, or :class:`ConfigError` naming the bad part."""
    if not isinstance(spec, str) or not spec.startswith(SCHEME):
        raise ConfigError(f"--policy {spec!r}: a remote policy is remote://HOST:PORT, e.g. remote://127.0.0.1:8765")
    parts = urlsplit("ws://" + spec[len(SCHEME):])
    try:
        port = parts.port
    except ValueError:
        port = -1
    if not parts.hostname or port is None or port < 1 or parts.query or parts.fragment or parts.username or parts.password:
        raise ConfigError(f"--policy {spec}: expected remote://HOST:PORT with PORT in 1..65535, e.g. remote://127.0.0.1:8765")
    name = parts.path.strip("/") or None
    kwargs: dict[str, Any] = {}
    for key, value in (options or {}).items():
        if key == "token":
            raise ConfigError(f"remote policy: the token is read from ${TOKEN_ENV} only (options are written into results files)")
        if key not in OPTIONS:
            raise ConfigError(f"remote policy takes no option {key!r}; its options: {', '.join(OPTIONS)}")
        kwargs[key] = _number(key, value, integer=key == "retries")
    return RemoteConfig(parts.hostname, port, expect_policy=name, **kwargs)


def _number(key: str, value: object, integer: bool) -> int | float:
    if isinstance(value, bool):
        raise ConfigError(f"remote policy option {key}={value!r}: expected a number")
    try:
        number = int(value) if integer else float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        want = f"an integer in 0..{MAX_RETRIES}" if integer else "a finite number of seconds > 0"
        raise ConfigError(f"remote policy option {key}={value!r}: expected {want}") from None
    return number


class _Unreachable(Exception):
    """The transport failed (refused, reset, no answer in time): worth a reconnect. ``reason``: the short cause."""

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


class _Refused(Exception):
    """The server answered and said no (version, token, task): a reconnect would not help."""


class RemotePolicy(Policy):
    """A policy behind ``python -m simassembly.serve``; see the module docstring.

    ``name`` is ``remote://HOST:PORT/<the server's policy>`` and ``fingerprint`` the server's. After
    each call, ``last_server_s`` is the server's compute time of the last predict [s] (``None`` after a
    reseed), ``last_roundtrip_s`` the time from sending the request to decoding its reply [s], so
    ``last_roundtrip_s - last_server_s`` is what the transport added, and ``last_reconnects`` how many
    reconnects the call needed. Pickling keeps the configuration, not the connection: the copy
    connects when first used.
    """

    protocol_version = PROTOCOL_VERSION  # a class attribute so tests can speak another version

    def __init__(self, config: RemoteConfig, task: str | None = None) -> None:
        self.config, self.task = config, task
        self._conn: ClientConnection | None = None
        self._last_seed: int | None = None
        self._next_id = 1
        self.last_server_s: float | None = None
        self.last_roundtrip_s: float | None = None
        self.last_reconnects = 0
        self.server_policy: str | None = None
        self.server_version: str | None = None
        self.fingerprint = None
        self.name = f"remote://{config.address}"
        try:
            self._open()
        except (_Unreachable, _Refused) as exc:
            raise ConfigError(str(exc)) from None

    @classmethod
    def from_spec(cls, spec: str, task: str | None = None, options: dict[str, Any] | None = None) -> RemotePolicy:
        """The policy of ``remote://HOST:PORT[/NAME]`` for ``task``, options as strings (``--policy-opt``)."""
        return cls(parse_spec(spec, options), task=task)

    # -- connection
    def _open(self) -> None:
        """Connect and handshake; then the server holds this client's last seed again."""
        cfg = self.config
        where = cfg.address
        uri = f"ws://{where}"
        try:
            conn = connect(uri, open_timeout=cfg.connect_timeout_s, max_size=MAX_MESSAGE_BYTES, compression=None,
                           proxy=None if is_loopback(cfg.host) else True,  # a proxy from the environment must not catch loopback
                           close_timeout=1.0, user_agent_header=f"{CLIENT_NAME}/{__version__}", **_DIRECT)
        except ConnectionRefusedError:
            raise _Unreachable(f"no policy server at {where} (connection refused); start one with "
                               f"python -m simassembly.serve --policy NAME --port {cfg.port}", "connection refused") from None
        except TimeoutError:
            why = f"no answer within connect_timeout_s={cfg.connect_timeout_s:g} s"
            raise _Unreachable(f"no policy server at {where} ({why})", why) from None
        except (InvalidHandshake, InvalidURI) as exc:
            raise _Refused(f"{where} is not a policy server ({type(exc).__name__}: {exc})") from None
        except OSError as exc:
            why = str(exc.strerror or exc)
            raise _Unreachable(f"no policy server at {where} ({why})", why) from None
        hello = {"type": "hello", "protocol": self.protocol_version, "client": CLIENT_NAME, "client_version": __version__,
                 "task": self.task, "token": os.environ.get(TOKEN_ENV) or None}
        try:
            reply = self._exchange(conn, hello, cfg.connect_timeout_s)
            self._check_welcome(reply)
            self._conn = conn
            if self._last_seed is not None:
                reply = self._exchange(conn, {"type": "reseed", "seed": self._last_seed}, cfg.timeout_s)
                if reply["type"] != "ok":
                    raise _Refused(self._server_error(reply, f"reseed({self._last_seed})"))
        except BaseException:
            self._conn = None
            conn.close()
            raise

    def _exchange(self, conn: ClientConnection, msg: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        """Send ``msg`` and read one reply; transport failures become :class:`_Unreachable`."""
        try:
            conn.send(pack(msg))
            frame = conn.recv(timeout=timeout_s)
        except TimeoutError:
            why = f"no answer to {msg['type']} within {timeout_s:g} s"
            raise _Unreachable(f"policy server at {self.config.address}: {why}", why) from None
        except (ConnectionClosed, OSError) as exc:
            why = f"dropped the connection ({_why(exc)})"
            raise _Unreachable(f"policy server at {self.config.address} {why}", why) from None
        try:
            return unpack(frame)
        except ProtocolError as exc:
            raise _Refused(f"policy server at {self.config.address} sent a bad reply: {exc}") from None

    def _check_welcome(self, reply: dict[str, Any]) -> None:
        where = self.config.address
        if reply["type"] == "error" and reply.get("code") == "version_mismatch":
            theirs = reply.get("protocol")
            raise _Refused(f"policy server at {where} speaks protocol v{theirs}, this client v{self.protocol_version}; "
                           "install matching simassembly versions on both sides")
        if reply["type"] == "error":
            raise _Refused(self._server_error(reply, "hello"))
        if reply["type"] != "welcome":
            raise _Refused(f"policy server at {where} answered hello with {reply['type']!r}, not welcome")
        try:
            version = field_of(reply, "protocol", int)
            policy = field_of(reply, "policy", str)
            fingerprint = field_of(reply, "fingerprint", str, optional=True)
        except ProtocolError as exc:
            raise _Refused(f"policy server at {where} sent a bad welcome: {exc}") from None
        if version != self.protocol_version:
            raise _Refused(f"policy server at {where} speaks protocol v{version}, this client v{self.protocol_version}")
        if self.config.expect_policy is not None and policy != self.config.expect_policy:
            raise _Refused(f"policy server at {where} serves {policy!r}, not {self.config.expect_policy!r}")
        if self.server_policy is not None and (policy, fingerprint) != (self.server_policy, self.fingerprint):
            # a restarted server with another model: its predictions must not join this run's
            raise _Refused(f"policy server at {where} now serves {policy!r} (fingerprint {fingerprint}), "
                           f"not {self.server_policy!r} (fingerprint {self.fingerprint}) as when this run began")
        self.server_policy, self.fingerprint = policy, fingerprint
        self.server_version = reply.get("server_version") if isinstance(reply.get("server_version"), str) else None
        self.name = f"remote://{where}/{policy}"

    def _server_error(self, reply: dict[str, Any], what: str) -> str:
        """A server ``error`` reply to ``what`` as one line: the server's message and its code."""
        code, message = reply.get("code"), reply.get("message")
        message = message if isinstance(message, str) else repr(reply)[:200]
        if code == "policy_error":
            return f"policy server at {self.config.address}: the policy raised {message}"
        return f"policy server at {self.config.address} refused {what}: {message} [{code}]"

    def _drop(self) -> None:
        conn, self._conn = self._conn, None
        if conn is not None:
            conn.close()

    def _call(self, msg: dict[str, Any]) -> tuple[dict[str, Any], float]:
        """``msg``'s reply and its round trip [s], reconnecting up to ``retries`` times; else :class:`PolicyError`."""
        cfg = self.config
        self.last_reconnects = 0
        first: _Unreachable | None = None  # what broke the connection, for the message if reconnecting fails
        while True:
            try:
                if self._conn is None:
                    self._open()
                assert self._conn is not None
                t0 = time.perf_counter()
                try:
                    self._conn.send(pack(msg))
                    frame = self._conn.recv(timeout=cfg.timeout_s)
                except TimeoutError:
                    self._drop()  # a late reply must not be read as the next call's
                    raise PolicyError(f"policy server at {cfg.address} did not answer {msg['type']} "
                                      f"within timeout_s={cfg.timeout_s:g} s") from None
                except (ConnectionClosed, OSError) as exc:
                    why = f"dropped the connection ({_why(exc)})"
                    raise _Unreachable(f"policy server at {cfg.address} {why}", why) from None
                reply = unpack(frame)
                return reply, time.perf_counter() - t0
            except _Unreachable as exc:
                self._drop()
                first = first or exc
                if self.last_reconnects >= cfg.retries:
                    if not self.last_reconnects:
                        raise PolicyError(f"{exc} (retries=0)") from None
                    n = self.last_reconnects
                    raise PolicyError(f"policy server at {cfg.address}: {first.reason}; {n} reconnect "
                                      f"attempt{'s' * (n != 1)} failed (last: {exc.reason})") from None
                time.sleep(min(BACKOFF_S * 2**self.last_reconnects, BACKOFF_MAX_S))
                self.last_reconnects += 1
            except _Refused as exc:
                self._drop()
                raise PolicyError(str(exc)) from None
            except ProtocolError as exc:
                self._drop()
                raise PolicyError(f"policy server at {cfg.address} sent a bad reply to {msg['type']}: {exc}") from None

    # -- Policy
    def reseed(self, seed: int) -> None:
        """Send the trial seed; after a reconnect it is sent again before the next request."""
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
            raise PolicyError(f"reseed({seed!r}): the seed must be an integer")
        self._last_seed = int(seed)
        reply, rt = self._call({"type": "reseed", "seed": self._last_seed})
        self.last_server_s, self.last_roundtrip_s = None, rt
        if reply["type"] == "error":
            raise PolicyError(self._server_error(reply, f"reseed({seed})"))
        if reply["type"] != "ok":
            self._drop()
            raise PolicyError(f"policy server at {self.config.address} answered reseed with {reply['type']!r}, not ok")

    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray) -> PosePrediction:
        clouds = {}
        for key, cloud in (("cloud_a", cloud_a), ("cloud_b", cloud_b)):
            c = np.asarray(cloud, dtype=np.float64)
            if c.ndim != 2 or c.shape[1] != 3 or not 1 <= len(c) <= MAX_POINTS:
                raise PolicyError(f"{key} has shape {c.shape}; expected (N, 3) with N in 1..{MAX_POINTS}")
            clouds[key] = encode_array(c)
        rid, self._next_id = self._next_id, self._next_id + 1
        reply, rt = self._call({"type": "predict", "id": rid, **clouds})
        self.last_roundtrip_s, self.last_server_s = rt, None
        where = self.config.address
        if reply["type"] == "error":
            raise PolicyError(self._server_error(reply, "predict"))
        try:
            if reply["type"] != "prediction" or reply.get("id") != rid:
                raise ProtocolError(f"expected the prediction of request {rid}, got {reply['type']!r} of {reply.get('id')!r}")
            compute_s = field_of(reply, "compute_s", float)
            m_a = decode_array(reply.get("m_a"), "m_a", shape=(4, 4), finite=False)  # PosePrediction names a NaN
            m_b = decode_array(reply.get("m_b"), "m_b", shape=(4, 4), finite=False)
        except ProtocolError as exc:
            self._drop()  # out of step with the server: start afresh on the next call
            raise PolicyError(f"policy server at {where} sent a bad prediction: {exc}") from None
        self.last_server_s = compute_s
        try:
            return PosePrediction(m_a=m_a, m_b=m_b)
        except PolicyError as exc:
            raise PolicyError(f"policy server at {where} returned an invalid pose: {exc}") from None

    def close(self) -> None:
        self._drop()

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_conn": None}


def _why(exc: BaseException) -> str:
    if isinstance(exc, ConnectionClosed):
        rcvd = exc.rcvd
        return f"closed: {rcvd.code} {rcvd.reason}".strip() if rcvd is not None else "closed without a close frame"
    return f"{type(exc).__name__}: {exc}"
