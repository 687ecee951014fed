"""Bottle: a cap (A) onto a bottle (B).

Shape (canonical assembled frame, metres): B is a bottle standing on z=0,
revolved about canonical z: a cylindrical body of radius ``body_radius``, a
conical shoulder ``shoulder_height`` tall narrowing to the neck, and a
straight neck of outer radius ``neck_radius`` and length ``neck_height`` whose
mouth rim is the bottle's top at ``mouth_z = height``. The mouth is a bore of
radius ``neck_radius - neck_wall`` down the neck; below it the bottle is solid
(a filled bottle: its mass is set directly). The rim's outer edge is
chamfered (``RIM_CHAMFER``). A is a cap: a closed cylinder, a top disc
``top_thickness`` thick whose underside rests on the mouth rim, and a skirt
(inner radius ``neck_radius + cap_clearance``, wall ``skirt_thickness``) that
hangs ``skirt_depth`` down over the neck, its inner lower edge chamfered as a
lead-in. A press-on (snap) cap: threads are not modelled. The radial
clearance is small enough (1-2 mm against a 12-16 mm neck) that a cap 20 mm
off the axis or tilted 15 degrees collides with the neck instead of seating.

Exact convex pieces: bottle body + shoulder (1 solid), neck tube (24 wedges);
cap top disc (1 solid), skirt (24 wedges).

Parameter keys ([lo, hi] ranges, metres): ``body_radius``, ``height`` (mouth
rim above the base), ``shoulder_height``, ``neck_radius`` (outer),
``neck_height`` (at least ``skirt_depth + NECK_EXPOSED``: some neck shows
below the seated cap), ``neck_wall``, ``cap_clearance`` (radial, skirt to
neck), ``skirt_thickness``, ``skirt_depth``, ``top_thickness``.

Grasp: the cap itself from above (its diameter, 30-41 mm with the shipped
ranges, is well inside the 2F-85's 85 mm stroke): TCP z = canonical -z on the
axis, the pads' lower edge ``PAD_RIM_MARGIN`` above the skirt's rim, so they
clear the table at the pick and the shoulder at the place; width = cap
diameter. One grasp: the planner turns it about the cap's continuous
symmetry axis.
Rest pose: the cap right side up on the table, resting on its skirt's rim.

Success (``[success]`` of the task file, beyond the generic pose tolerance): the cap's top underside
within ``seat_tolerance_mm`` of the mouth rim, its axis there within ``centre_tolerance_mm`` of the
neck's (a cap seated over the neck is centred to its clearance), and tilted at most
``level_tolerance_deg``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..geometry import Symmetry, make_pose
from ..hardware import GRIPPER_MAX_OPENING, PAD_HALF_LENGTH
from .base import Family, Grasp, ObjectPair, Part, RestPose
from .primitives import revolve, revolved_pieces, top_down_rotation
from .registry import register_family

SEGMENTS = 24  # wedges per annular wall
PAD_RIM_MARGIN = 0.006  # pads' lower edge above the skirt's rim [m]
NECK_EXPOSED = 0.004  # least neck length below the seated skirt [m]
RIM_CHAMFER = 0.0008  # mouth rim's outer edge [m]
LEAD_IN = 0.0008  # skirt's inner lower edge [m]
MIN_BODY_HEIGHT = 0.05  # cylindrical body below the shoulder [m]
BOTTLE_MASS, CAP_MASS = 0.45, 0.025  # [kg]


@dataclass(frozen=True)
class BottleFeatures:
    """Lengths of one bottle + cap in the canonical frame [m]."""

    mouth_z: float  # the mouth rim (bottle top) height
    neck_radius: float  # outer
    bore_radius: float  # the mouth's
    neck_base_z: float  # where the shoulder meets the neck
    cap_seat_z: float  # the cap top's underside (= mouth_z when assembled)
    skirt_bottom_z: float  # the skirt's rim
    skirt_inner_radius: float
    cap_clearance: float  # radial, skirt to neck
    cap_top_z: float


@dataclass(frozen=True)
class BottleCriteria:
    seat_tolerance: float = field(metadata={"unit": "mm"})  # [m] cap top's underside to the mouth rim
    centre_tolerance: float = field(metadata={"unit": "mm"})  # [m] cap axis to neck axis, at the rim
    level_tolerance: float = field(metadata={"unit": "deg"})  # [rad] cap tilt


@register_family
class Bottle(Family):
    name = "bottle"
    shape_keys = ("body_radius", "height", "shoulder_height", "neck_radius", "neck_height", "neck_wall", "cap_clearance",
                  "skirt_thickness", "skirt_depth", "top_thickness")
    Features = BottleFeatures
    Criteria = BottleCriteria

    def generate(self, params: Mapping[str, float], shape_seed: int) -> ObjectPair:
        return _generate(dict(params), shape_seed)

    def check(self, T_b_a: np.ndarray, pair: ObjectPair, criteria: BottleCriteria) -> str | None:
        f: BottleFeatures = pair.features
        p = T_b_a[:3, :3] @ np.array([0.0, 0.0, f.cap_seat_z]) + T_b_a[:3, 3]  # the cap's seat centre in B's frame
        seat = float(p[2]) - f.mouth_z
        off = float(math.hypot(p[0], p[1]))
        tilt = math.acos(float(np.clip(T_b_a[2, 2], -1.0, 1.0)))
        if abs(seat) > criteria.seat_tolerance or off > criteria.centre_tolerance or tilt > criteria.level_tolerance:
            return (f"cap_not_seated: top underside {seat * 1000:+.1f} mm from the mouth rim, {off * 1000:.1f} mm off the neck "
                    f"axis, tilted {math.degrees(tilt):.1f} deg")
        return None


def _generate(p: dict[str, float], shape_seed: int) -> ObjectPair:
    """One bottle + cap pair from its sampled parameters."""
    Rb, H, hs, rn, hn, wn = (p[k] for k in ("body_radius", "height", "shoulder_height", "neck_radius", "neck_height", "neck_wall"))
    c, ts, sd, tt = p["cap_clearance"], p["skirt_thickness"], p["skirt_depth"], p["top_thickness"]
    z_nb = H - hn  # neck base
    z_body = z_nb - hs  # body top, where the shoulder starts
    r_bore = rn - wn
    if not (rn < Rb and r_bore > 0.0 and wn > 2 * RIM_CHAMFER and ts > 2 * LEAD_IN):
        raise ConfigError(f"bottle: neck radius {rn * 1000:.1f} mm, wall {wn * 1000:.1f} mm and skirt {ts * 1000:.1f} mm make "
                          f"no neck inside a {Rb * 1000:.1f} mm body")
    if z_body < MIN_BODY_HEIGHT or hn < sd + NECK_EXPOSED:
        raise ConfigError(f"bottle: height {H * 1000:.0f} mm leaves a {z_body * 1000:.0f} mm body (>= {MIN_BODY_HEIGHT * 1000:.0f}), "
                          f"or neck {hn * 1000:.1f} mm is shorter than skirt {sd * 1000:.1f} mm + {NECK_EXPOSED * 1000:.0f} mm")

    body_rz = [[0, 0], [Rb, 0], [Rb, z_body], [rn, z_nb], [0, z_nb]]
    neck_rz = [[r_bore, z_nb], [rn, z_nb], [rn, H - RIM_CHAMFER], [rn - RIM_CHAMFER, H], [r_bore, H]]
    bottle_mesh = revolve([*body_rz[:4], *neck_rz[2:], [r_bore, z_nb], [0, z_nb]])
    bottle_pieces = revolved_pieces([body_rz], SEGMENTS) + revolved_pieces([neck_rz], SEGMENTS)

    r_si = rn + c  # skirt inner radius
    Rc = r_si + ts  # cap outer radius
    z_bot, top = H - sd, H + tt
    if 2 * Rc > GRIPPER_MAX_OPENING - 0.02:
        raise ConfigError(f"bottle: a {2 * Rc * 1000:.0f} mm cap leaves the 2F-85 no opening margin")
    skirt_rz = [[r_si, z_bot + LEAD_IN], [r_si + LEAD_IN, z_bot], [Rc, z_bot], [Rc, H], [r_si, H]]
    disc_rz = [[0, H], [Rc, H], [Rc, top], [0, top]]
    cap_mesh = revolve([[0, H], [r_si, H], *skirt_rz[:3], [Rc, top], [0, top]])
    cap_pieces = revolved_pieces([disc_rz], SEGMENTS) + revolved_pieces([skirt_rz], SEGMENTS)

    z_tcp = z_bot + PAD_RIM_MARGIN + PAD_HALF_LENGTH
    grasps = (Grasp(make_pose(top_down_rotation(0.0), [0.0, 0.0, z_tcp]), 2 * Rc),)
    rest = (RestPose(make_pose(translation=[0.0, 0.0, -z_bot])),)
    sym = Symmetry.from_annotation({"rotation": {"z": 0}})
    return ObjectPair(
        task="bottle",
        shape_seed=shape_seed,
        a=Part("cap", cap_mesh, CAP_MASS, 0.8, (0.85, 0.20, 0.15, 1.0), tuple(cap_pieces)),
        b=Part("bottle", bottle_mesh, BOTTLE_MASS, 0.8, (0.30, 0.60, 0.45, 1.0), tuple(bottle_pieces)),
        symmetry_a=sym,
        symmetry_b=sym,
        grasps=grasps,
        rest_poses=rest,
        insertion_axis=np.array([0.0, 0.0, -1.0]),
        features=BottleFeatures(mouth_z=H, neck_radius=rn, bore_radius=r_bore, neck_base_z=z_nb, cap_seat_z=H, skirt_bottom_z=z_bot,
                                skirt_inner_radius=r_si, cap_clearance=c, cap_top_z=top),
        params=p,
    )
