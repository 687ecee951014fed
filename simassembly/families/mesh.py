"""Mesh pairs: object pairs read from mesh files, every robot annotation derived (docs/guides/own_objects.md, "Mesh pairs").

A mesh pair's shapes are not generated: they come from a pair folder (A's and B's meshes in the assembled
pose, an optional ``pair.toml``), read and annotated by :mod:`simassembly.meshpairs`, and a mesh task's
``TaskSpec`` makes its pairs from the folders it lists (``tasks/spec.py``). So this family has no shape
keys, and :meth:`MeshFamily.generate` only says where its pairs come from.

Features (derived, canonical frame): the direction A leaves B along, how far A travels along it while B
still hems it in, A's sideways clearance, A's centre, and the pair's own tolerances from ``pair.toml``.

Success (``[success]`` of the task file, beyond the generic pose tolerance): A's centre at most
``seat_tolerance_mm`` out of its seat along the insertion axis (``a_not_seated``), within the pair's own
tolerances when its ``pair.toml`` tightens them (``pose_out_of_tolerance``). That A rests on B, touching
nothing else and not sunk into it, is the generic contact predicate the mesh tasks enable
(``[success] rests_on_b``, ``eval/checks.py``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from .base import Family, ObjectPair
from .registry import register_family


@dataclass(frozen=True)
class MeshFeatures:
    """What a mesh pair's check reads, derived from its meshes (canonical frame, [m])."""

    withdrawal: tuple[float, float, float]  # A leaves B along it: (0, 0, 1) on a table, (0, 1, 0) on a wall
    travel: float  # how far A moves along it while B still hems it in
    clearance: float  # A's least sideways free motion when assembled (inf: none)
    centre_a: tuple[float, float, float]  # A's centre (its bounding box's), the point whose displacement is checked
    seat_tolerance: float | None = None  # the pair's own tolerances (pair.toml [tolerances]); None: the task's
    max_translation: float | None = None
    max_rotation: float | None = None  # [rad]


@dataclass(frozen=True)
class MeshCriteria:
    seat_tolerance: float = field(metadata={"unit": "mm"})  # [m] A's centre out of its seat along the withdrawal


@register_family
class MeshFamily(Family):
    name = "mesh"
    shape_keys = ()
    Features = MeshFeatures
    Criteria = MeshCriteria

    def generate(self, params: Mapping[str, float], shape_seed: int) -> ObjectPair:
        raise ConfigError("family 'mesh' reads its pairs from pair folders, it generates none: name them in a task "
                          "file's `pairs` key or run python -m simassembly.run --pairs DIR")

    def check(self, T_b_a: np.ndarray, pair: ObjectPair, criteria: MeshCriteria) -> str | None:
        f: MeshFeatures = pair.features
        c = np.asarray(f.centre_a, float)
        shift = T_b_a[:3, :3] @ c + T_b_a[:3, 3] - c
        out = float(shift @ np.asarray(f.withdrawal, float))  # > 0: A stands proud of its seat
        seat = f.seat_tolerance if f.seat_tolerance is not None else criteria.seat_tolerance
        if out > seat:
            return f"a_not_seated: A {out * 1000:.1f} mm out of its seat along the insertion axis (allowed {seat * 1000:.1f} mm)"
        if f.max_translation is not None or f.max_rotation is not None:
            t_err = float(np.linalg.norm(shift))
            r_err = pair.symmetry_a.rotation_error(T_b_a[:3, :3], np.eye(3))
            if (f.max_translation is not None and t_err > f.max_translation) or (f.max_rotation is not None and r_err > f.max_rotation):
                lim_t = "-" if f.max_translation is None else f"{f.max_translation * 1000:.1f}"
                lim_r = "-" if f.max_rotation is None else f"{math.degrees(f.max_rotation):.1f}"
                return (f"pose_out_of_tolerance: {t_err * 1000:.1f} mm / {math.degrees(r_err):.1f} deg vs the pair's own "
                        f"{lim_t} mm / {lim_r} deg")
        return None
