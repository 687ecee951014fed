"""How a trial's seed becomes its randomness: one home, so every command and worker draws the same trial.

Trial ``seed`` picks the shape ``shape_seeds[seed % len(shape_seeds)]`` of its split, draws the
initial pose from :func:`trial_rng` and the scan's noise and resampling from :func:`scan_rng`; a
policy with randomness of its own is reseeded with ``seed`` itself. Same seed -> same trial.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

_INITIAL_POSE_STREAM = 0x5CE4E
_SCAN_STREAM = 0x5CA4


def shape_seed_for_trial(shape_seeds: Sequence[int], seed: int) -> int:
    """The shape a trial of ``seed`` assembles, cycling through ``shape_seeds``."""
    return shape_seeds[seed % len(shape_seeds)]


def trial_rng(seed: int) -> np.random.Generator:
    """The generator of a trial's initial pose."""
    return np.random.default_rng([seed, _INITIAL_POSE_STREAM])


def scan_rng(seed: int) -> np.random.Generator:
    """The generator of a trial's scan (depth noise, resampling)."""
    return np.random.default_rng([seed, _SCAN_STREAM])
