"""The one boundary around every call into a policy's code: a factory, ``reseed``, ``predict``.

:func:`call_policy` runs the call and turns whatever goes wrong inside it into one error (the caller's
``error`` class: :class:`~simassembly.errors.PolicyError` for a trial, :class:`~simassembly.errors.ConfigError`
for a factory):

* any exception, ``BaseException`` included: a ``sys.exit`` or a ``KeyboardInterrupt`` *raised by the policy*
  must not end the run as if it had passed;
* a call that does not return within its time limit (:func:`policy_timeout`, ``SIMASSEMBLY_POLICY_TIMEOUT_S``).

Only a real interrupt goes through: a Ctrl-C (SIGINT) or a SIGTERM delivered while the call runs. The
boundary tells it from a policy's own ``raise KeyboardInterrupt`` by watching those signals during the call.

On the main thread the limit is a ``SIGALRM`` timer, which interrupts Python code of the policy (a loop, a
``sleep``) where it stands. Elsewhere (a server's thread) the call runs in a helper thread that is abandoned
when it overruns: Python cannot stop a thread, but the run goes on.

:class:`GuardedPolicy` wraps a policy that came from outside (a plugin, a ``module:Factory`` path, an object
handed to :func:`simassembly.evaluate`): it reads ``uses_ground_truth`` once, when it is made, and answers False
for ever after, so a policy cannot claim one thing when it is checked and another when a trial asks.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np

from ..errors import ConfigError, PolicyError, SimAssemblyError
from .base import GroundTruth, Policy, PosePrediction

TIMEOUT_ENV = "SIMASSEMBLY_POLICY_TIMEOUT_S"
DEFAULT_TIMEOUT_S = 300.0  # [s] per call: a checkpoint's load or one predict on a slow CPU stays well inside
MAX_TIMEOUT_S = 86400.0
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

T = TypeVar("T")


def policy_timeout() -> float:
    """The time limit [s] of one call into a policy: ``SIMASSEMBLY_POLICY_TIMEOUT_S`` or :data:`DEFAULT_TIMEOUT_S`;
    ConfigError for a value that is not a number in (0, 86400]."""
    text = os.environ.get(TIMEOUT_ENV)
    if text is None or text.strip() == "":
        return DEFAULT_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0.0 < value <= MAX_TIMEOUT_S):
        raise ConfigError(f"{TIMEOUT_ENV}={text!r}: expected seconds, a number in (0, {MAX_TIMEOUT_S:g}]")
    return value


class _Overran(BaseException):
    """Raised into the policy's frame by the timer: a BaseException so that its ``except Exception`` does not swallow it."""


def call_policy(what: str, fn: Callable[[], T], error: type[SimAssemblyError] = PolicyError,
                timeout_s: float | None = None, passes: tuple[type[BaseException], ...] = ()) -> T:
    """``fn()``, or ``error("<what> ...")`` when it raises anything or overruns ``timeout_s`` (default
    :func:`policy_timeout`). An ``error`` raised by ``fn`` itself (a policy's own PolicyError, a factory's
    ConfigError), or one of ``passes`` (the suite's own errors from a built-in), passes unchanged. A real Ctrl-C
    or SIGTERM during the call raises KeyboardInterrupt."""
    limit = policy_timeout() if timeout_s is None else float(timeout_s)
    passes = (error, *passes)
    if threading.current_thread() is not threading.main_thread():
        return _call_in_thread(what, fn, error, limit, passes)
    stopped: list[int] = []
    previous = {s: signal.getsignal(s) for s in _STOP_SIGNALS}
    watched = [s for s in _STOP_SIGNALS if callable(previous[s])]  # Python's Ctrl-C handler, the run's SIGTERM one

    def on_stop(signum, frame):
        stopped.append(signum)
        previous[signum](signum, frame)  # raises KeyboardInterrupt, as it would have without the boundary
        raise KeyboardInterrupt(f"signal {signum}")

    def on_alarm(signum, frame):
        raise _Overran()

    prev_alarm = signal.signal(signal.SIGALRM, on_alarm)
    for s in watched:
        signal.signal(s, on_stop)
    outer, _ = signal.setitimer(signal.ITIMER_REAL, limit)  # an enclosing boundary's timer, resumed after this one
    started = time.monotonic()
    try:
        return fn()
    except _Overran:
        raise error(f"{what} did not return within {limit:g} s ({TIMEOUT_ENV} sets the limit)") from None
    except KeyboardInterrupt:
        if stopped:
            raise
        raise error(f"{what} raised KeyboardInterrupt (not an interrupt of the run's)") from None
    except passes:
        raise
    except BaseException as exc:
        raise error(f"{what} raised {type(exc).__name__}: {exc}") from exc
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, prev_alarm)
        for s in watched:
            signal.signal(s, previous[s])
        if outer > 0.0:
            signal.setitimer(signal.ITIMER_REAL, max(outer - (time.monotonic() - started), 1e-3))


def _call_in_thread(what: str, fn: Callable[[], T], error: type[SimAssemblyError], limit: float,
                    passes: tuple[type[BaseException], ...]) -> T:
    out: dict[str, object] = {}

    def target() -> None:
        try:
            out["value"] = fn()
        except BaseException as exc:  # handed to the caller's thread below
            out["exc"] = exc

    worker = threading.Thread(target=target, name=f"policy {what}", daemon=True)
    worker.start()
    worker.join(limit)
    if worker.is_alive():
        raise error(f"{what} did not return within {limit:g} s ({TIMEOUT_ENV} sets the limit)")
    exc = out.get("exc")
    if exc is None:
        return out["value"]  # type: ignore[return-value]
    if isinstance(exc, passes):
        raise exc
    raise error(f"{what} raised {type(exc).__name__}: {exc}") from exc


def checked_prediction(pred: object, what: str = "predict") -> PosePrediction:
    """A fresh :class:`PosePrediction` of copies of ``pred``'s transforms, validated again: what a policy writes into
    its prediction after returning it (a NaN, a shear) never reaches the planner. PolicyError for anything else."""
    if not isinstance(pred, PosePrediction):
        raise PolicyError(f"{what} returned a {type(pred).__name__}, not a PosePrediction")
    try:
        return PosePrediction(np.array(pred.m_a, dtype=float, copy=True), np.array(pred.m_b, dtype=float, copy=True))
    except PolicyError as exc:
        raise PolicyError(f"{what} returned {exc}") from None
    except Exception as exc:  # a subclass whose fields are not arrays at all
        raise PolicyError(f"{what} returned an unreadable PosePrediction ({type(exc).__name__}: {exc})") from None


class GuardedPolicy(Policy):
    """An outside policy behind the boundary: every method through :func:`call_policy`, predictions through
    :func:`checked_prediction`, and never handed the ground truth (``uses_ground_truth`` was read once, when it was
    wrapped, and refused if claimed)."""

    uses_ground_truth = False

    def __init__(self, inner: Policy, spec: str):
        if not isinstance(inner, Policy):
            raise ConfigError(f"policy {spec!r}: the factory returned a {type(inner).__name__}, not a simassembly.policies.Policy "
                              "(subclass it and implement predict(cloud_a, cloud_b) -> PosePrediction)")
        claims = call_policy(f"policy {spec!r}: uses_ground_truth", lambda: inner.uses_ground_truth, ConfigError)
        if claims is not False:
            raise ConfigError(f"policy {spec!r} claims uses_ground_truth = {claims!r}: only the built-in oracles may see "
                              "the true poses")
        name = call_policy(f"policy {spec!r}: name", lambda: inner.name, ConfigError)
        fingerprint = call_policy(f"policy {spec!r}: fingerprint", lambda: inner.fingerprint, ConfigError)
        if fingerprint is not None and not isinstance(fingerprint, str):
            raise ConfigError(f"policy {spec!r}: fingerprint = {fingerprint!r}: expected a string or None")
        self.inner, self.spec = inner, spec
        self.name, self.fingerprint = str(name), fingerprint

    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray) -> PosePrediction:
        return checked_prediction(call_policy("predict", lambda: self.inner.predict(cloud_a, cloud_b)))

    def predict_batch(self, clouds: Sequence[tuple[np.ndarray, np.ndarray]]) -> list[PosePrediction]:
        out = call_policy("predict_batch", lambda: self.inner.predict_batch(clouds))
        if not isinstance(out, list) or len(out) != len(clouds):
            raise PolicyError(f"predict_batch returned {type(out).__name__} of the wrong length, not {len(clouds)} predictions")
        return [checked_prediction(p, "predict_batch") for p in out]

    def reseed(self, seed: int) -> None:
        call_policy("reseed", lambda: self.inner.reseed(seed))

    def close(self) -> None:
        call_policy("close", self.inner.close)

    def observe_ground_truth(self, truth: GroundTruth) -> None:
        raise PolicyError(f"policy {self.spec!r} is not handed the ground truth")

    def __getattr__(self, attr: str):  # what a caller reads off the policy it made (a server's last_server_s, ...)
        if attr in ("inner", "spec"):
            raise AttributeError(attr)
        return getattr(self.inner, attr)
