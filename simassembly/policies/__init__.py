"""Pose policies by name. Learned policies import torch lazily, inside their own modules."""

from __future__ import annotations

import math
from collections.abc import Callable

from ..errors import ConfigError, UnknownNameError
from .base import GroundTruth, Policy, PosePrediction
from .learned import LEARNED

__all__ = ["GroundTruth", "Policy", "PosePrediction", "POLICY_NAMES", "LEARNED_NAMES", "make_policy", "parse_pose_noise"]


def parse_pose_noise(text: str) -> tuple[float, float]:
    """``"MM,DEG"`` -> (metres, radians); both non-negative."""
    parts = text.split(",")
    try:
        mm, deg = (float(p) for p in parts)
    except ValueError:
        raise ConfigError(f"--pose-noise {text!r}: expected MM,DEG, e.g. 30,20") from None
    if mm < 0 or deg < 0 or not math.isfinite(mm + deg):
        raise ConfigError(f"--pose-noise {text!r}: both values must be finite and >= 0")
    return mm / 1000.0, math.radians(deg)


def _oracle(**_: object) -> Policy:
    from .oracle import OraclePolicy

    return OraclePolicy()


def _noisy_oracle(pose_noise: str = "30,20", **_: object) -> Policy:
    from .oracle import NoisyOraclePolicy

    noise_m, noise_rad = parse_pose_noise(pose_noise)
    return NoisyOraclePolicy(noise_m, noise_rad)


def _learned(name: str) -> Callable[..., Policy]:
    def make(task: str | None = None, checkpoint: str | None = None, **_: object) -> Policy:
        from .learned import LearnedPosePolicy

        return LearnedPosePolicy(name, task=task, checkpoint=checkpoint)

    return make


LEARNED_NAMES = tuple(LEARNED)  # policies/learned.py imports torch only when a policy is made
_FACTORIES: dict[str, Callable[..., Policy]] = {"oracle": _oracle, "noisy-oracle": _noisy_oracle,
                                                **{n: _learned(n) for n in LEARNED_NAMES}}
POLICY_NAMES = tuple(sorted(_FACTORIES))


def make_policy(name: str, **options: object) -> Policy:
    """The policy registered as ``name``; unknown names list the valid ones.

    Options a policy does not use are ignored: ``pose_noise`` ("MM,DEG", noisy-oracle),
    ``task`` and ``checkpoint`` (learned policies pick ``policies/<name>/<task>.pt``).
    """
    if name not in _FACTORIES:
        raise UnknownNameError("policy", name, _FACTORIES)
    return _FACTORIES[name](**options)
