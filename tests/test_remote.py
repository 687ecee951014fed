"""The policy server and its client: bit-for-bit predictions, handshake errors, tokens, dropped servers, bad messages.

Servers run in a thread on a free loopback port (``PolicyServer``), or as ``python -m simassembly.serve`` in a
subprocess where the test kills or signals it. The test policies are factories of this module, which the
subprocess imports as ``tests.test_remote:SeededPolicy`` from the repository root.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import msgpack
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed, ConnectionClosedOK, InvalidStatus
from websockets.sync.client import connect

from simassembly.errors import ConfigError, PolicyError
from simassembly.geometry import axis_angle_to_matrix, make_pose, random_unit_vector
from simassembly.policies import Policy, PosePrediction, make_policy
from simassembly.policies.oracle import OraclePolicy
from simassembly.policies.protocol import (
    PROTOCOL_VERSION,
    TOKEN_ENV,
    PolicyServer,
    ProtocolError,
    ServerConfig,
    decode_array,
    encode_array,
    pack,
    unpack,
)
from simassembly.policies.remote import RemotePolicy, parse_spec
from simassembly.serve import build_server
from simassembly.serve import main as serve_main

REPO = Path(__file__).resolve().parent.parent
SEEDED_SPEC = "tests.test_remote:SeededPolicy"


# ----------------------------------------------------------------------------- test policies
class SeededPolicy(Policy):
    """Cheap, and random of its own: a turn drawn from the trial seed, about each cloud's centroid."""

    name = "seeded"

    def __init__(self, task: str | None = None, delay_s: str = "0") -> None:
        self.task, self.delay_s = task, float(delay_s)
        self._rng = np.random.default_rng(0)

    def reseed(self, seed: int) -> None:
        self._rng = np.random.default_rng([seed, 0x7E57])

    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray) -> PosePrediction:
        if self.delay_s:
            time.sleep(self.delay_s)
        ms = []
        for cloud in (cloud_a, cloud_b):
            R = axis_angle_to_matrix(random_unit_vector(self._rng), self._rng.uniform(0, np.pi))
            ms.append(make_pose(R, -R @ cloud.mean(axis=0)))
        return PosePrediction(*ms)


class BadPolicy(Policy):
    """Returns what ``kind`` says: a NaN, a shear, a NaN smuggled past PosePrediction's check, or raises."""

    name = "bad"

    def __init__(self, kind: str) -> None:
        self.kind = kind

    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray) -> PosePrediction:
        if self.kind == "nan":
            return PosePrediction(np.full((4, 4), np.nan), np.eye(4))
        if self.kind == "shear":
            m = np.eye(4)
            m[0, 1] = 0.3
            return PosePrediction(np.eye(4), m)
        if self.kind == "smuggled":  # a server that skips the check: the client's own check must catch it
            pred = object.__new__(PosePrediction)
            object.__setattr__(pred, "m_a", np.full((4, 4), np.nan))
            object.__setattr__(pred, "m_b", np.eye(4))
            return pred
        raise RuntimeError("the model fell over")


def _clouds(seed: int = 0, n: int = 1024) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 3)) * 0.03 + [0.4, 0.1, 0.05], rng.normal(size=(n, 3)) * 0.05 + [0.5, -0.1, 0.05]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def serving(policy: Policy | object, name: str = "seeded", **config) -> Iterator[str]:
    """A server in this process for ``policy`` (an instance for every task, or a ``task -> Policy`` factory); yields its spec."""
    factory = (lambda task: policy) if isinstance(policy, Policy) else policy
    with PolicyServer(factory, ServerConfig(**{"port": 0, **config}), policy_name=name) as server:
        host, port = server.address
        yield f"remote://{host}:{port}"


@contextlib.contextmanager
def serve_process(*flags: str, env: dict | None = None) -> Iterator[tuple[subprocess.Popen, int]]:
    """``python -m simassembly.serve`` on a free port; yields it and its port once it says it is listening."""
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "simassembly.serve", "--port", str(port), *flags], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1", **(env or {})})
    try:
        line = proc.stdout.readline()  # the listening line; EOF if it failed
        assert "listening" in line, (line, proc.stderr.read() if proc.poll() is not None else "")
        assert f"port={port}" in line and f"protocol={PROTOCOL_VERSION}" in line, line
        yield proc, port
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
        proc.stdout.close()
        proc.stderr.close()


# ----------------------------------------------------------------------------- predictions
def test_served_predictions_equal_in_process_bit_for_bit():
    local, served = SeededPolicy(), SeededPolicy()
    with serving(served) as spec:
        remote = make_policy(spec, task="cup")
        assert remote.name == f"{spec}/seeded" and remote.fingerprint is None
        for seed in (0, 1, 7):
            a, b = _clouds(seed)
            local.reseed(seed)
            remote.reseed(seed)
            want, got = local.predict(a, b), remote.predict(a, b)
            assert np.array_equal(want.m_a, got.m_a) and np.array_equal(want.m_b, got.m_b)
            assert got.m_a.dtype == np.float64 and got.m_a.flags.writeable
            assert 0 < remote.last_server_s <= remote.last_roundtrip_s
        remote.close()


def test_twobytwo_served_for_bread_equals_in_process():
    a, b = _clouds(3)
    local = make_policy("twobytwo", task="bread")
    want = local.predict(a, b)
    with build_server("twobytwo", (), ServerConfig(port=0)) as server:
        host, port = server.address
        remote = make_policy(f"remote://{host}:{port}", task="bread")
        remote.reseed(3)
        got = remote.predict(a, b)
        assert remote.name.endswith("/twobytwo") and remote.fingerprint == local.fingerprint
        remote.close()
    assert np.array_equal(want.m_a, got.m_a) and np.array_equal(want.m_b, got.m_b)


def test_each_connection_keeps_its_own_seed():
    """Two clients of one task: a reseed by one does not change what the other's reseed + predict gives."""
    local = SeededPolicy()
    with serving(SeededPolicy()) as spec:
        one, two = make_policy(spec, task="cup"), make_policy(spec, task="cup")
        a, b = _clouds()
        one.reseed(1)
        two.reseed(2)
        local.reseed(1)
        assert np.array_equal(one.predict(a, b).m_a, local.predict(a, b).m_a)
        local.reseed(2)
        assert np.array_equal(two.predict(a, b).m_a, local.predict(a, b).m_a)
        one.close()
        two.close()


def test_one_policy_per_task_built_once():
    built: list[str | None] = []

    def factory(task):
        built.append(task)
        return SeededPolicy(task)

    with serving(factory) as spec:
        clients = [make_policy(spec, task=t) for t in ("cup", "cup", "plug", None)]
        for c in clients:
            c.close()
    assert built == ["cup", "plug", None]


def test_concurrent_clients_are_served():
    with serving(SeededPolicy(delay_s="0.05")) as spec:
        errors: list[BaseException] = []

        def work() -> None:
            try:
                p = make_policy(spec, task="cup")
                for s in range(3):
                    p.reseed(s)
                    p.predict(*_clouds(s))
                p.close()
            except BaseException as exc:  # reported below
                errors.append(exc)

        threads = [threading.Thread(target=work) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=30)
        assert not errors, errors


def test_a_pickled_remote_policy_reconnects_when_used():
    with serving(SeededPolicy()) as spec:
        remote = make_policy(spec, task="cup")
        copy = pickle.loads(pickle.dumps(remote))
        assert copy._conn is None and copy.name == remote.name
        copy.reseed(4)
        remote.reseed(4)
        a, b = _clouds()
        assert np.array_equal(copy.predict(a, b).m_a, remote.predict(a, b).m_a)
        copy.close()
        remote.close()


# ----------------------------------------------------------------------------- handshake failures
def test_version_mismatch_names_both_versions():
    with serving(SeededPolicy(), protocol_version=PROTOCOL_VERSION + 1) as spec:
        with pytest.raises(ConfigError, match=f"speaks protocol v{PROTOCOL_VERSION + 1}, this client v{PROTOCOL_VERSION}"):
            make_policy(spec, task="cup")

    class Newer(RemotePolicy):
        protocol_version = PROTOCOL_VERSION + 1

    with serving(SeededPolicy()) as spec:
        with pytest.raises(ConfigError, match=f"speaks protocol v{PROTOCOL_VERSION}, this client v{PROTOCOL_VERSION + 1}"):
            Newer.from_spec(spec, task="cup")


def test_connection_refused_at_construction_is_a_clear_error():
    port = _free_port()
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=rf"no policy server at 127\.0\.0\.1:{port} \(connection refused\)"):
        make_policy(f"remote://127.0.0.1:{port}", task="cup")
    assert time.perf_counter() - t0 < 2


def test_token_is_required_when_the_server_has_one(monkeypatch):
    with serving(SeededPolicy(), token="s3cret") as spec:
        monkeypatch.delenv(TOKEN_ENV, raising=False)
        with pytest.raises(ConfigError, match=f"needs a token.*{TOKEN_ENV}.*unauthorized"):
            make_policy(spec, task="cup")
        monkeypatch.setenv(TOKEN_ENV, "s3cre")
        with pytest.raises(ConfigError, match="missing or wrong token"):
            make_policy(spec, task="cup")
        monkeypatch.setenv(TOKEN_ENV, "s3cret")
        remote = make_policy(spec, task="cup")
        remote.predict(*_clouds())
        remote.close()


def test_a_refused_token_disconnects():
    with serving(SeededPolicy(), token="s3cret") as spec:
        with connect("ws://" + spec.removeprefix("remote://"), compression=None, proxy=None) as ws:
            ws.send(pack({"type": "hello", "protocol": PROTOCOL_VERSION, "task": "cup", "token": "nope"}))
            assert unpack(ws.recv(timeout=5))["code"] == "unauthorized"
            with pytest.raises(ConnectionClosedOK):  # the server hung up
                ws.recv(timeout=5)


def test_the_server_must_serve_the_named_policy():
    with serving(SeededPolicy()) as spec:
        make_policy(f"{spec}/seeded", task="cup").close()
        with pytest.raises(ConfigError, match="serves 'seeded', not 'twobytwo'"):
            make_policy(f"{spec}/twobytwo", task="cup")


def test_a_policy_the_server_cannot_build_fails_at_construction():
    def factory(task):
        raise ConfigError(f"no checkpoint for {task}")

    with serving(factory) as spec:
        with pytest.raises(ConfigError, match="no checkpoint for cup.*policy_unavailable"):
            make_policy(spec, task="cup")
        with pytest.raises(ConfigError, match="not a task name"):
            make_policy(spec, task="../../etc/passwd")


# ----------------------------------------------------------------------------- oracles are never served
def test_an_oracle_cannot_be_served():
    for name in ("oracle", "noisy-oracle"):
        with pytest.raises(ConfigError, match="ground truth"):
            build_server(name, (), ServerConfig(port=0))
    with pytest.raises(ConfigError, match="ground truth"):
        PolicyServer(lambda task: OraclePolicy(), ServerConfig(port=0)).add("cup", OraclePolicy())
    with serving(lambda task: OraclePolicy()) as spec:  # a factory that hands one over anyway
        with pytest.raises(ConfigError, match="ground truth"):
            make_policy(spec, task="cup")


# ----------------------------------------------------------------------------- bad predictions
@pytest.mark.parametrize("kind, needle", [("nan", "NaN"), ("shear", "not a rigid transform"),
                                          ("smuggled", "invalid pose.*NaN"), ("raise", "RuntimeError: the model fell over")])
def test_a_bad_prediction_is_a_policy_error_at_the_client(kind, needle):
    with serving(BadPolicy(kind)) as spec:
        remote = make_policy(spec, task="cup")
        with pytest.raises(PolicyError, match=needle):
            remote.predict(*_clouds())
        with pytest.raises(PolicyError, match=needle):
            remote.predict(*_clouds())  # the connection survives a policy error: the next request is answered too
        remote.close()


@pytest.mark.slow
def test_a_slow_server_times_out_then_recovers():
    with serving(SeededPolicy(delay_s="0.5")) as spec:
        remote = make_policy(spec, task="cup", options={"timeout_s": "0.1"})
        t0 = time.perf_counter()
        with pytest.raises(PolicyError, match="did not answer predict within timeout_s=0.1 s"):
            remote.predict(*_clouds())
        assert time.perf_counter() - t0 < 0.5
        fast = make_policy(spec, task="cup", options={"timeout_s": "5"})
        fast.predict(*_clouds())
        fast.close()
        remote.close()


# ----------------------------------------------------------------------------- dropped servers
@pytest.mark.slow
def test_a_killed_server_makes_predict_fail_after_bounded_retries():
    with serve_process("--policy", SEEDED_SPEC) as (proc, port):
        remote = make_policy(f"remote://127.0.0.1:{port}", task="cup", options={"retries": "2"})
        remote.reseed(0)
        remote.predict(*_clouds())
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        t0 = time.perf_counter()
        needle = rf"127\.0\.0\.1:{port}: dropped the connection.*; 2 reconnect attempts failed \(last: connection refused\)"
        with pytest.raises(PolicyError, match=needle):
            remote.predict(*_clouds())
        elapsed = time.perf_counter() - t0
        assert elapsed < 5, elapsed
        assert remote.last_reconnects == 2
        remote.close()


def test_a_restarted_server_is_reconnected_and_reseeded():
    port = _free_port()
    local = SeededPolicy()
    a, b = _clouds()
    with serving(SeededPolicy(), port=port) as spec:
        remote = make_policy(spec, task="cup", options={"retries": "3"})
        remote.reseed(5)
    with serving(SeededPolicy(), port=port):  # a fresh policy: it holds seed 5 only if the client sends it again
        got = remote.predict(a, b)
        assert remote.last_reconnects >= 1
    local.reseed(5)
    assert np.array_equal(got.m_a, local.predict(a, b).m_a)
    remote.close()


def test_sigterm_stops_the_server_cleanly():
    with serve_process("--policy", SEEDED_SPEC, "--policy-opt", "delay_s=0") as (proc, port):
        remote = make_policy(f"remote://127.0.0.1:{port}", task="cup")
        remote.predict(*_clouds())
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=15) == 0
        assert "stopped" in proc.stderr.read()
        remote.close()


# ----------------------------------------------------------------------------- the command line
@pytest.mark.parametrize("flags, needles", [
    (["--host", "0.0.0.0"], ["0.0.0.0", "--allow-remote", "--token"]),
    (["--host", "0.0.0.0", "--allow-remote"], ["0.0.0.0", "--token"]),
    (["--host", "0.0.0.0", "--token", "t"], ["0.0.0.0", "--allow-remote"]),
    (["--port", "0"], ["--port 0", "1..65535"]),
    (["--port", "70000"], ["--port 70000", "1..65535"]),
    (["--policy", "magic"], ["magic", "twobytwo", "package.module:Factory"]),
    (["--policy", "oracle"], ["oracle", "ground truth"]),
    (["--policy-opt", "bogus=1"], ["bogus", "checkpoint"]),
    (["--policy", "remote://127.0.0.1:1"], ["cannot be served again"]),
])
def test_bad_flags_exit_2(capsys, monkeypatch, flags, needles):
    monkeypatch.delenv(TOKEN_ENV, raising=False)
    argv = ["--policy", "twobytwo", *flags] if "--policy" not in flags else flags
    assert serve_main(argv) == 2
    err = capsys.readouterr().err
    assert all(n in err for n in needles), err


def test_remote_flags_with_a_token_pass_validation(monkeypatch):
    from simassembly.serve import config_from, parse_args

    monkeypatch.setenv(TOKEN_ENV, "from-env")
    cfg = config_from(parse_args(["--policy", "twobytwo", "--host", "0.0.0.0", "--allow-remote"]))
    assert cfg.token == "from-env" and cfg.host == "0.0.0.0"


# ----------------------------------------------------------------------------- client options
@pytest.mark.parametrize("spec, options, needle", [
    ("remote://127.0.0.1", {}, "remote://HOST:PORT"),
    ("remote://127.0.0.1:0", {}, "PORT in 1..65535"),
    ("remote://127.0.0.1:99999", {}, "PORT in 1..65535"),
    ("remote://:8765", {}, "remote://HOST:PORT"),
    ("remote://127.0.0.1:8765", {"timeout_s": "-1"}, "timeout_s='-1'|timeout_s=-1.0"),
    ("remote://127.0.0.1:8765", {"timeout_s": "nan"}, "timeout_s=nan"),
    ("remote://127.0.0.1:8765", {"connect_timeout_s": "soon"}, "connect_timeout_s='soon'"),
    ("remote://127.0.0.1:8765", {"retries": "11"}, "retries=11.*0..10"),
    ("remote://127.0.0.1:8765", {"retries": "1.5"}, "retries='1.5'"),
    ("remote://127.0.0.1:8765", {"token": "x"}, TOKEN_ENV),
    ("remote://127.0.0.1:8765", {"threads": "2"}, "no option 'threads'.*timeout_s, retries, connect_timeout_s"),
])
def test_bad_client_options_are_config_errors(spec, options, needle):
    with pytest.raises(ConfigError, match=needle):
        parse_spec(spec, options)


def test_spec_parsing():
    cfg = parse_spec("remote://[::1]:9000/twobytwo", {"retries": "0", "timeout_s": "2.5"})
    assert (cfg.host, cfg.port, cfg.retries, cfg.timeout_s, cfg.expect_policy) == ("::1", 9000, 0, 2.5, "twobytwo")
    assert cfg.address == "[::1]:9000"


# ----------------------------------------------------------------------------- the wire
def test_arrays_decode_strictly():
    a = np.arange(12.0).reshape(4, 3)
    enc = msgpack.unpackb(pack({"x": encode_array(a)}))["x"]
    assert np.array_equal(decode_array(enc, "x", shape=(None, 3)), a)
    f4 = {"dtype": "<f4", "shape": [4, 3], "data": a.astype("<f4").tobytes()}
    assert np.array_equal(decode_array(f4, "x", shape=(4, 3)), a)
    bad = [
        ({**enc, "dtype": "<i8"}, "dtype"),
        ({**enc, "dtype": ">f8"}, "dtype"),
        ({**enc, "shape": [3, 4]}, r"shape \(3, 4\), expected \(N, 3\)"),
        ({**enc, "shape": [5, 3]}, "96 bytes of data for shape"),
        ({**enc, "shape": [4, True]}, "not a list of non-negative integers"),
        ({**enc, "data": "text"}, "expected bytes"),
        ({**enc, "extra": 1}, "expected an array"),
        ([1, 2, 3], "expected an array"),
        (encode_array(np.full((2, 3), np.nan)), "NaN"),
    ]
    for obj, needle in bad:
        with pytest.raises(ProtocolError, match=needle):
            decode_array(msgpack.unpackb(pack({"x": obj}))["x"] if isinstance(obj, dict) else obj, "x", shape=(None, 3))


def test_malformed_messages_get_errors_and_the_server_goes_on():
    with serving(SeededPolicy()) as spec:
        with connect("ws://" + spec.removeprefix("remote://"), compression=None, proxy=None) as ws:
            def ask(frame) -> dict:
                ws.send(frame)
                return unpack(ws.recv(timeout=5))

            cloud = encode_array(_clouds()[0])
            assert ask(b"\xc1 not msgpack")["code"] == "bad_message"
            assert ask("a text frame")["code"] == "bad_message"
            assert ask(pack([1, 2]))["code"] == "bad_message"
            assert ask(pack({"type": "launch"}))["code"] == "bad_message"
            assert ask(pack({"type": "predict", "id": 1, "cloud_a": cloud, "cloud_b": cloud}))["code"] == "handshake_required"
            assert ask(pack({"type": "hello", "protocol": "1"}))["code"] == "bad_message"
            assert ask(pack({"type": "hello", "protocol": PROTOCOL_VERSION, "task": "cup"}))["type"] == "welcome"
            assert ask(pack({"type": "reseed", "seed": "one"}))["code"] == "bad_message"
            assert ask(pack({"type": "reseed", "seed": True}))["code"] == "bad_message"
            r = ask(pack({"type": "predict", "id": 2, "cloud_a": {**cloud, "shape": [1, 3]}, "cloud_b": cloud}))
            assert r["code"] == "bad_message" and r["id"] == 2 and "bytes of data" in r["message"]
            nan = encode_array(np.full((8, 3), np.nan))
            assert "NaN" in ask(pack({"type": "predict", "id": 3, "cloud_a": nan, "cloud_b": cloud}))["message"]
            assert ask(pack({"type": "reseed", "seed": 1}))["type"] == "ok"
            r = ask(pack({"type": "predict", "id": 4, "cloud_a": cloud, "cloud_b": cloud}))
            assert r["type"] == "prediction" and r["id"] == 4
        remote = make_policy(spec, task="cup")  # and others are still served
        remote.predict(*_clouds())
        remote.close()


def test_oversized_clouds_are_refused():
    with serving(SeededPolicy(), max_points=100) as spec:
        remote = make_policy(spec, task="cup")
        with pytest.raises(PolicyError, match="1025 points; this server takes 1..100"):
            remote.predict(*_clouds(n=1025))
        with pytest.raises(PolicyError, match=r"cloud_a has shape \(4, 2\)"):  # checked before sending
            remote.predict(np.zeros((4, 2)), np.zeros((4, 3)))
        remote.close()


# ----------------------------------------------------------------------------- limits on strangers
def test_a_large_frame_before_hello_is_refused_unread_and_the_server_goes_on():
    with serving(SeededPolicy()) as spec:
        with connect("ws://" + spec.removeprefix("remote://"), compression=None, proxy=None, max_size=None) as ws:
            ws.send(b"\x00" * (4 * 2**20))  # 4 MiB before any hello: the limit is 64 KiB until a welcome
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=5)
            assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009  # "message too big"
        with connect("ws://" + spec.removeprefix("remote://"), compression=None, proxy=None) as ws:  # a welcome lifts it
            ws.send(pack({"type": "hello", "protocol": PROTOCOL_VERSION, "task": "cup"}))
            assert unpack(ws.recv(timeout=5))["type"] == "welcome"
            big = encode_array(np.zeros((200_000, 3)))  # 4.8 MB of cloud
            ws.send(pack({"type": "predict", "id": 1, "cloud_a": big, "cloud_b": big}))
            assert unpack(ws.recv(timeout=30))["type"] == "prediction"


def test_a_connection_without_hello_is_closed_after_the_timeout():
    with serving(SeededPolicy(), hello_timeout_s=0.3) as spec:
        with connect("ws://" + spec.removeprefix("remote://"), compression=None, proxy=None) as ws:
            t0 = time.monotonic()
            reply = unpack(ws.recv(timeout=10))
            assert reply["code"] == "hello_timeout" and 0.2 < time.monotonic() - t0 < 5
            with pytest.raises(ConnectionClosed):
                ws.recv(timeout=5)
        remote = make_policy(spec, task="cup")  # a client that says hello at once is unaffected
        remote.predict(*_clouds())
        remote.close()


def test_connections_past_the_cap_are_turned_away_and_a_freed_slot_is_reused():
    with serving(SeededPolicy(), max_connections=2) as spec:
        url = "ws://" + spec.removeprefix("remote://")
        with contextlib.ExitStack() as stack:
            held = [stack.enter_context(connect(url, compression=None, proxy=None)) for _ in range(2)]
            time.sleep(0.2)  # both handlers running
            with pytest.raises(InvalidStatus) as refused:
                with connect(url, compression=None, proxy=None, open_timeout=5):
                    pass
            assert refused.value.response.status_code == 503
            held[0].close()
            time.sleep(0.3)
            remote = make_policy(spec, task="cup")
            remote.predict(*_clouds())
            remote.close()


def test_interleaved_clients_each_draw_their_own_random_stream():
    """Several predicts per reseed, two clients taking turns: each gets the draws it gets in process."""
    a, b = _clouds()
    want = {}
    for seed in (1, 2):
        local = SeededPolicy()
        local.reseed(seed)
        want[seed] = [local.predict(a, b).m_a for _ in range(3)]
    with serving(SeededPolicy()) as spec:
        clients = {1: make_policy(spec, task="cup"), 2: make_policy(spec, task="cup")}
        for seed, c in clients.items():
            c.reseed(seed)
        got = {1: [], 2: []}
        for _ in range(3):
            for seed, c in clients.items():
                got[seed].append(c.predict(a, b).m_a)
        for c in clients.values():
            c.close()
    for seed in (1, 2):
        assert all(np.array_equal(w, g) for w, g in zip(want[seed], got[seed], strict=True)), seed


# ----------------------------------------------------------------------------- latency (printed, not asserted)
def test_report_added_latency_over_loopback(capsys):
    """Median of (round trip - server compute) per predict of two 1024-point clouds; see it with ``pytest -s``."""
    with serving(SeededPolicy()) as spec:
        remote = make_policy(spec, task="cup")
        a, b = _clouds()
        for _ in range(20):  # warm-up
            remote.predict(a, b)
        added, total = [], []
        for _ in range(300):
            remote.predict(a, b)
            added.append(remote.last_roundtrip_s - remote.last_server_s)
            total.append(remote.last_roundtrip_s)
        remote.close()
    with capsys.disabled():
        print(f"\nremote predict over loopback, 2 x 1024 points: added latency median {1e3 * statistics.median(added):.3f} ms "
              f"(p90 {1e3 * np.percentile(added, 90):.3f} ms), round trip median {1e3 * statistics.median(total):.3f} ms")
