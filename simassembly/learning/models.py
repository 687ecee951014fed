"""The learned pose networks by architecture name: their config classes, constructors, checkpoint I/O.

``twostep``: the 2BY2 two-step network and its ablations (encoder, single scale,
joint) — :mod:`.twostep`; ``se3assembly``: the SE(3)-Assembly joint baseline —
:mod:`.se3assembly`. Every network has ``training_poses(batch)`` (poses for the
loss) and ``predict(points_a, points_b, info_a, info_b)`` (test time), both
returning ``(pose_a, pose_b)`` as :class:`.twostep.PoseOutput`.
"""

from __future__ import annotations

import dataclasses

from torch import nn

from ..errors import UnknownNameError
from .se3assembly import SE3AssemblyConfig, SE3AssemblyNet
from .twostep import TwoStepConfig, TwoStepNet

ARCHS: dict[str, tuple[type, type]] = {"twostep": (TwoStepConfig, TwoStepNet),
                                        "se3assembly": (SE3AssemblyConfig, SE3AssemblyNet)}


def config_from_dict(arch: str, values: dict):
    """The arch's config dataclass from a checkpoint's dict (lists back to tuples; unknown keys are an error)."""
    if arch not in ARCHS:
        raise UnknownNameError("architecture", arch, ARCHS)
    cls = ARCHS[arch][0]
    kw = {}
    for f in dataclasses.fields(cls):
        if f.name in values:
            v = values[f.name]
            kw[f.name] = tuple(v) if isinstance(v, list) else v
    extra = set(values) - {f.name for f in dataclasses.fields(cls)}
    if extra:
        raise TypeError(f"unknown {arch} config keys: {sorted(extra)}")
    return cls(**kw)


def build_network(arch: str, cfg) -> nn.Module:
    if arch not in ARCHS:
        raise UnknownNameError("architecture", arch, ARCHS)
    return ARCHS[arch][1](cfg)


def arch_of(cfg) -> str:
    for name, (cls, _) in ARCHS.items():
        if isinstance(cfg, cls):
            return name
    raise TypeError(f"not a network config: {type(cfg).__name__}")
