"""Task families: one module each (generator, typed features, success predicate), registered where defined.

See :mod:`simassembly.families.base` for the interface and :mod:`simassembly.families.registry`
for how modules are found. Sampling uses ``np.random.default_rng(shape_seed)`` only: the same seed
and ranges give the same pair, bit for bit.
"""

from __future__ import annotations

from .base import Family, Grasp, NoCriteria, ObjectPair, Part, PlanOutline, RestPose
from .registry import family_names, generate_pair, get_family, register_family, sample_shape_params

__all__ = ["Family", "NoCriteria", "ObjectPair", "Part", "PlanOutline", "Grasp", "RestPose", "family_names", "generate_pair", "get_family",
           "register_family", "sample_shape_params"]
