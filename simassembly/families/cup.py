"""Cup: a lid (A) onto an open cup (B).

Shape (canonical assembled frame, metres): B is an open cup standing on z=0,
axis = canonical z, outer radius ``outer_radius`` at the rim and
``outer_radius - taper`` at the foot, wall ``wall`` (horizontal), floor
``bottom`` thick, rim at ``rim_z = height``. A is a lid: a disc of radius
``outer_radius + lid_overhang`` and ``lid_thickness`` whose underside lies
on the rim (z = rim_z); a lip ring hangs ``lip_depth`` down inside the rim
(outer radius = the cup's inner radius at the lip's lower end minus
``lip_clearance``, ``lip_thickness`` thick); a knob (cylinder ``knob_radius``
x ``knob_height``) stands on the disc for a grasp from above.

Exact convex pieces: cup floor (1 solid), cup wall (24 wedges); lid disc and
knob (1 solid each), lip (24 wedges).

Parameter keys ([lo, hi] ranges, metres): ``outer_radius`` (rim outer
radius), ``height``, ``wall``, ``taper`` (outer radius lost at the foot),
``bottom``, ``lid_overhang``, ``lid_thickness``, ``lip_clearance`` (radial,
lip to cup wall), ``lip_depth``, ``lip_thickness``, ``knob_radius``,
``knob_height``.

Grasps: four yaws (0, 45, 90, 135 deg) of a top-down grasp on the knob (TCP z
= canonical -z), TCP on the axis at knob mid-height or higher so the pads'
lower edge stays >= 3 mm above the disc top; width = knob diameter.
Rest pose: the lid right side up on the table, resting on its lip.

Success (``[success]`` of the task file, beyond the generic pose tolerance): the lid's underside
within ``seat_tolerance_mm`` of the rim and tilted at most ``level_tolerance_deg``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..geometry import Symmetry, make_pose
from ..hardware import PAD_HALF_LENGTH
from .base import Family, Grasp, ObjectPair, Part, RestPose
from .primitives import revolve, revolved_pieces, top_down_rotation
from .registry import register_family

SEGMENTS = 24  # wedges per annular wall
PAD_DISC_MARGIN = 0.0035  # pads' lower edge above the lid disc [m]
CUP_MASS, LID_MASS = 0.25, 0.06  # [kg]


@dataclass(frozen=True)
class CupFeatures:
    """Lengths of one cup + lid in the canonical frame [m]."""

    rim_z: float  # cup top height
    cup_inner_radius: float  # at the rim
    lid_seat_z: float  # lid disc underside (= rim_z when assembled)
    lip_depth: float
    lip_clearance: float
    knob_top_z: float


@dataclass(frozen=True)
class CupCriteria:
    seat_tolerance: float = field(metadata={"unit": "mm"})  # [m] lid underside to rim
    level_tolerance: float = field(metadata={"unit": "deg"})  # [rad] lid tilt


@register_family
class Cup(Family):
    name = "cup"
    shape_keys = ("outer_radius", "height", "wall", "taper", "bottom", "lid_overhang", "lid_thickness", "lip_clearance",
                  "lip_depth", "lip_thickness", "knob_radius", "knob_height")
    Features = CupFeatures
    Criteria = CupCriteria

    def generate(self, params: Mapping[str, float], shape_seed: int) -> ObjectPair:
        return _generate(dict(params), shape_seed)

    def check(self, T_b_a: np.ndarray, pair: ObjectPair, criteria: CupCriteria) -> str | None:
        f: CupFeatures = pair.features
        seat = float(T_b_a[2, 3] + f.lid_seat_z) - f.rim_z
        tilt = math.acos(float(np.clip(T_b_a[2, 2], -1.0, 1.0)))
        if abs(seat) > criteria.seat_tolerance or tilt > criteria.level_tolerance:
            return f"lid_not_seated: underside {seat * 1000:+.1f} mm from the rim, tilted {math.degrees(tilt):.1f} deg"
        return None


def _generate(p: dict[str, float], shape_seed: int) -> ObjectPair:
    """One cup + lid pair from its sampled parameters."""
    R, H, w, t, b = p["outer_radius"], p["height"], p["wall"], p["taper"], p["bottom"]

    def r_out(z: float) -> float:
        return R - t * (1.0 - z / H)

    def r_in(z: float) -> float:
        return r_out(z) - w

    cup_mesh = revolve([[0, 0], [r_out(0), 0], [R, H], [R - w, H], [r_in(b), b], [0, b]])
    cup_pieces = revolved_pieces([[[0, 0], [r_out(0), 0], [r_out(b), b], [0, b]]], SEGMENTS)
    cup_pieces += revolved_pieces([[[r_in(b), b], [r_out(b), b], [R, H], [R - w, H]]], SEGMENTS)

    RL, tl, ld, lt = R + p["lid_overhang"], p["lid_thickness"], p["lip_depth"], p["lip_thickness"]
    lo = r_in(H - ld) - p["lip_clearance"]
    li = lo - lt
    if li <= 0.0 or H - ld <= b:
        raise ConfigError(f"cup: lip_clearance {p['lip_clearance'] * 1000:.1f} mm + lip_thickness {lt * 1000:.1f} mm leave no lip "
                          f"inside a {r_in(H - ld) * 1000:.1f} mm bore, or lip_depth {ld * 1000:.1f} mm reaches the floor")
    kr, kh = p["knob_radius"], p["knob_height"]
    top = H + tl
    lid_mesh = revolve(
        [[0, H], [li, H], [li, H - ld], [lo, H - ld], [lo, H], [RL, H], [RL, top], [kr, top], [kr, top + kh], [0, top + kh]]
    )
    lid_pieces = revolved_pieces(
        [[[0, H], [RL, H], [RL, top], [0, top]], [[0, top], [kr, top], [kr, top + kh], [0, top + kh]]], SEGMENTS
    )
    lid_pieces += revolved_pieces([[[li, H - ld], [lo, H - ld], [lo, H], [li, H]]], SEGMENTS)

    z_tcp = top + max(0.5 * kh, PAD_HALF_LENGTH + PAD_DISC_MARGIN)
    grasps = tuple(Grasp(make_pose(top_down_rotation(yaw), [0.0, 0.0, z_tcp]), 2 * kr) for yaw in np.deg2rad([0, 45, 90, 135]))
    rest = (RestPose(make_pose(translation=[0.0, 0.0, -(H - ld)])),)
    sym = Symmetry.from_annotation({"rotation": {"z": 0}})
    return ObjectPair(
        task="cup",
        shape_seed=shape_seed,
        a=Part("lid", lid_mesh, LID_MASS, 0.8, (0.20, 0.40, 0.80, 1.0), tuple(lid_pieces)),
        b=Part("cup", cup_mesh, CUP_MASS, 0.8, (0.92, 0.90, 0.85, 1.0), tuple(cup_pieces)),
        symmetry_a=sym,
        symmetry_b=sym,
        grasps=grasps,
        rest_poses=rest,
        insertion_axis=np.array([0.0, 0.0, -1.0]),
        features=CupFeatures(rim_z=H, cup_inner_radius=R - w, lid_seat_z=H, lip_depth=ld, lip_clearance=p["lip_clearance"],
                             knob_top_z=top + kh),
        params=p,
    )
