"""Pose policies: the interface (:mod:`.base`), the oracles, learned checkpoints, plugins and remote servers.

:func:`make_policy` turns a policy spec (``--policy``) and its options into a :class:`Policy`
(:mod:`.registry`). Learned policies import torch lazily, inside their own modules.
"""

from __future__ import annotations

from .base import GroundTruth, Policy, PosePrediction
from .learned import LEARNED
from .registry import (
    BUILTIN_NAMES,
    ENTRY_POINT_GROUP,
    IN_PROCESS_SCHEME,
    PolicyOptions,
    check_policy_spec,
    make_policy,
    options_tuple,
    parse_policy_options,
    parse_pose_noise,
    plugin_names,
    policy_choices,
)

LEARNED_NAMES = tuple(LEARNED)  # policies/learned.py imports torch only when a policy is made
POLICY_NAMES = BUILTIN_NAMES  # the built-in names; policy_choices() adds installed plugins

__all__ = ["GroundTruth", "Policy", "PosePrediction", "POLICY_NAMES", "BUILTIN_NAMES", "LEARNED_NAMES", "ENTRY_POINT_GROUP",
           "IN_PROCESS_SCHEME",
           "PolicyOptions", "check_policy_spec", "make_policy", "options_tuple", "parse_policy_options", "parse_pose_noise", "plugin_names",
           "policy_choices"]
