"""Procedural object-pair generators, one per task family, and :func:`generate_pair`.

``GENERATORS`` maps a generator name (a task file's ``generator``) to its
``generate(shape_seed, ranges) -> ObjectPair``. Each generator module
documents its shape, its parameter keys (with units; ``DEFAULTS`` holds the
default ``[lo, hi]`` ranges) and the ``features`` it emits. Sampling uses
``np.random.default_rng(shape_seed)`` only: the same seed gives the same pair,
bit for bit.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

from ..errors import ConfigError, UnknownNameError
from . import bread, cup, flower, plug
from .base import Grasp, ObjectPair, Part, RestPose

GENERATORS: dict[str, Callable[..., ObjectPair]] = {
    "cup": cup.generate,
    "flower": flower.generate,
    "bread": bread.generate,
    "plug": plug.generate,
}

DEFAULT_RANGES: dict[str, Mapping[str, tuple[float, float]]] = {
    "cup": cup.DEFAULTS,
    "flower": flower.DEFAULTS,
    "bread": bread.DEFAULTS,
    "plug": plug.DEFAULTS,
}


def generate_pair(
    task_name: str, generator: str, shape_seed: int, ranges: Mapping[str, Sequence[float]] | None = None
) -> ObjectPair:
    """The pair of ``generator`` for ``shape_seed``, labelled with ``task_name``.

    ``ranges``: the task file's ``[shape]`` table, key -> ``[lo, hi]``; keys
    left out take the generator's defaults. Raises ``UnknownNameError`` for an
    unknown generator and ``ConfigError`` for an unknown key or a bad range.
    """
    if generator not in GENERATORS:
        raise UnknownNameError("generator", generator, GENERATORS)
    if isinstance(shape_seed, bool) or not isinstance(shape_seed, numbers.Integral) or shape_seed < 0:
        raise ConfigError(f"shape_seed must be a non-negative int, got {shape_seed!r}")
    pair = GENERATORS[generator](int(shape_seed), ranges or {})
    return replace(pair, task=task_name)


__all__ = ["GENERATORS", "DEFAULT_RANGES", "generate_pair", "ObjectPair", "Part", "Grasp", "RestPose"]
