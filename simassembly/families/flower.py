"""Flower: a flower (A) into a vase (B).

Shape (canonical assembled frame, metres): B is a vase revolved about z,
standing on z=0: foot radius ``base_ratio * body_radius``, widest
(``body_radius``) at ``bulge_frac * height``, a smooth shoulder into a
straight neck (inner radius ``neck_inner_radius``, wall ``neck_wall``) of
length ``neck_length`` up to the rim at ``height``; body wall ``wall``
(normal thickness), a thick ``floor`` (heavy base). A is a flower: a stem
cylinder (``stem_radius``) standing on the vase's inner floor (``stem_gap``
above it) and a spheroid head (horizontal radius ``head_radius``, vertical
semi-axis ``head_aspect * head_radius``) centred on the stem's top.
``stem_length`` is raised where needed so the stem leaves room above the
rim for a grasp (pads >= 15 mm above the rim, TCP >= 30 mm below the head
and >= 35 mm from the stand's head support).

Exact convex pieces: vase floor (1 solid), 7 body bands + 1 neck band x 16
wedges; flower stem and head (1 solid each).

Parameter keys ([lo, hi], metres unless said): ``body_radius``,
``base_ratio`` (-), ``bulge_frac`` (-), ``height``, ``neck_length``,
``neck_inner_radius``, ``neck_wall``, ``wall``, ``floor``,
``stem_radius``, ``stem_length``, ``head_radius``, ``head_aspect`` (-),
``stem_gap``, ``stand_height`` (stem axis above the table in the rest pose).

Grasps: up to three on the stem in the window above the rim; TCP on the stem
axis, TCP z = canonical +x (world -z in the rest pose), TCP y = canonical y
(across the stem); width = stem diameter.
Rest pose: the flower lying along the support x axis on a stand of two
90-degree V-blocks, one under the stem near its bottom and one cradling the
head, its stem axis ``stand_height`` above the table.

Success: the stem's foot inside the neck's radius and below the rim (the geometry decides; no
thresholds of its own).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..geometry import Symmetry, make_pose, rot_y, transform_points
from ..hardware import PAD_HALF_WIDTH
from .base import Family, Grasp, NoCriteria, ObjectPair, Part, RestPose
from .primitives import prism, revolve, revolved_pieces, union
from .registry import register_family

SEGMENTS = 16
BODY_BANDS = 7
RIM_CLEARANCE = 0.015  # pads' edge above the rim when inserted [m]
HEAD_CLEARANCE = 0.030  # TCP below the head [m]
SUPPORT_CLEARANCE = 0.035  # TCP to the nearest stand support along the stem [m]
HEAD_BLOCK_HALF = 0.008  # head V-block half length along the stem [m]
VASE_MASS, FLOWER_MASS, STAND_MASS = 0.5, 0.04, 1.0  # [kg]


def _vase_profile(p: dict[str, float]):
    """Outer and inner radius functions r_out(z), r_in(z) of the vase and the neck start z."""
    H, Rb, rn_in = p["height"], p["body_radius"], p["neck_inner_radius"]
    rn = rn_in + p["neck_wall"]
    r0, zb, zn = p["base_ratio"] * Rb, p["bulge_frac"] * H, H - p["neck_length"]

    def r_out(z):
        z = np.asarray(z, float)
        lower = r0 + (Rb - r0) * np.sin(0.5 * np.pi * np.clip(z / zb, 0, 1))
        upper = rn + (Rb - rn) * 0.5 * (1 + np.cos(np.pi * np.clip((z - zb) / (zn - zb), 0, 1)))
        return np.where(z <= zb, lower, upper)

    def slope(z):
        z = np.asarray(z, float)
        d_lower = (Rb - r0) * 0.5 * np.pi / zb * np.cos(0.5 * np.pi * np.clip(z / zb, 0, 1))
        d_upper = -(Rb - rn) * 0.5 * np.pi / (zn - zb) * np.sin(np.pi * np.clip((z - zb) / (zn - zb), 0, 1))
        return np.where(z <= zb, d_lower, d_upper)

    def r_in(z):
        z = np.asarray(z, float)
        return np.maximum(rn_in, r_out(z) - p["wall"] * np.sqrt(1 + slope(z) ** 2))

    return r_out, r_in, zn


def _v_block(x_c: float, half_len: float, half_w: float, apex: float, top: float) -> list:
    """A 90-degree V-block (two convex halves) along the support x axis, groove centred on y=0."""
    g = top - apex  # groove half-width at the top (45-degree faces)
    left = np.array([[-half_w, 0], [0, 0], [0, apex], [-g, top], [-half_w, top]])
    right = left * np.array([-1, 1])
    return [prism(half, x_c - half_len, x_c + half_len, axis="x") for half in (left, right)]


@dataclass(frozen=True)
class FlowerFeatures:
    """Lengths of one vase + flower in the canonical frame [m]."""

    rim_z: float
    neck_inner_radius: float
    neck_bottom_z: float  # where the neck's bore starts to widen into the body
    stem_bottom_z: float
    head_bottom_z: float


@register_family
class Flower(Family):
    name = "flower"
    shape_keys = ("body_radius", "base_ratio", "bulge_frac", "height", "neck_length", "neck_inner_radius", "neck_wall", "wall",
                  "floor", "stem_radius", "stem_length", "head_radius", "head_aspect", "stem_gap", "stand_height")
    Features = FlowerFeatures
    Criteria = NoCriteria

    def generate(self, params: Mapping[str, float], shape_seed: int) -> ObjectPair:
        return _generate(dict(params), shape_seed)

    def check(self, T_b_a: np.ndarray, pair: ObjectPair, criteria: NoCriteria) -> str | None:
        f: FlowerFeatures = pair.features
        foot = transform_points(T_b_a, np.array([[0.0, 0.0, f.stem_bottom_z]]))[0]
        r = float(np.hypot(foot[0], foot[1]))
        if r > f.neck_inner_radius or foot[2] > f.rim_z:
            return f"stem_not_in_neck: stem foot {r * 1000:.1f} mm off axis, {(foot[2] - f.rim_z) * 1000:+.0f} mm from the rim"
        return None


def _generate(p: dict[str, float], shape_seed: int) -> ObjectPair:
    """One vase + flower pair from its sampled parameters."""
    H, fl = p["height"], p["floor"]
    r_out, r_in, zn = _vase_profile(p)

    # --- vase
    knots = np.linspace(fl, zn, BODY_BANDS + 1)
    z_fine = np.union1d(np.linspace(fl, zn, 8 * BODY_BANDS + 1), [H])
    z_outer = np.union1d(np.linspace(0.0, fl, 4), z_fine)
    profile = [[0, 0]] + [[r_out(z), z] for z in z_outer] + [[r_in(z), z] for z in z_fine[::-1]] + [[0, fl]]
    vase_mesh = revolve(np.array(profile, float), sections=64)
    bands = [[[r_in(a), a], [r_out(a), a], [r_out(c), c], [r_in(c), c]] for a, c in zip(knots[:-1], knots[1:], strict=False)]
    bands.append([[r_in(zn), zn], [r_out(zn), zn], [r_out(H), H], [r_in(H), H]])
    vase_pieces = revolved_pieces([[[0, 0], [r_out(0), 0], [r_out(fl), fl], [0, fl]]], SEGMENTS)
    vase_pieces += revolved_pieces(bands, SEGMENTS)
    zz = np.linspace(fl, H, 400)
    widened = np.nonzero(r_in(zz) > p["neck_inner_radius"] + 1e-9)[0]
    neck_bottom = float(zz[widened[-1] + 1]) if len(widened) else fl

    # --- flower
    rs, Rh = p["stem_radius"], p["head_radius"]
    c = p["head_aspect"] * Rh
    z_sb = fl + p["stem_gap"]
    z_lo = H + RIM_CLEARANCE + PAD_HALF_WIDTH  # lowest grasp (pads 15 mm above the rim)
    need = z_lo - z_sb + max(c + HEAD_CLEARANCE, HEAD_BLOCK_HALF + SUPPORT_CLEARANCE) + 0.004
    L = max(p["stem_length"], need)
    z_st = z_sb + L  # head centre
    phi0 = np.arcsin(rs / Rh)
    phis = np.linspace(phi0, np.pi, 13)
    arc = [[Rh * np.sin(f), z_st - c * np.cos(f)] for f in phis]
    arc[-1][0] = 0.0
    flower_mesh = revolve(np.array([[0, z_sb], [rs, z_sb]] + arc, float), sections=32)
    z_join = arc[0][1]
    n_mer = 8  # meridian chords of the head piece; scaled so the polygon keeps the half-ellipse's area
    k_mer = np.sqrt(np.pi / (n_mer * np.sin(np.pi / n_mer)))
    head_poly = [[k_mer * Rh * np.sin(f), z_st - k_mer * c * np.cos(f)] for f in np.linspace(0, np.pi, n_mer + 1)]
    head_poly[0][0] = head_poly[-1][0] = 0.0
    flower_pieces = revolved_pieces([[[0, z_sb], [rs, z_sb], [rs, z_join], [0, z_join]]], SEGMENTS)
    flower_pieces += revolved_pieces([head_poly], 12)

    z_hi = min(z_st - c - HEAD_CLEARANCE, z_st - HEAD_BLOCK_HALF - SUPPORT_CLEARANCE)
    zs = [0.5 * (z_lo + z_hi)] if z_hi - z_lo < 0.010 else list(np.linspace(z_lo, z_hi, 3))
    R_tcp = rot_y(np.pi / 2)  # TCP z = canonical +x, TCP y = canonical y
    grasps = tuple(Grasp(make_pose(R_tcp, [0.0, 0.0, z]), 2 * rs) for z in zs)

    # --- stand: the flower lies along support x (canonical z -> support x, canonical x -> support -z)
    h = p["stand_height"]
    z_mid = 0.5 * (z_sb + z_st + c)
    T_support_a = make_pose(rot_y(np.pi / 2), [-z_mid, 0.0, h])
    gap = 0.0002
    stem_block = _v_block(z_sb + 0.015 - z_mid, 0.010, rs * 1.2 + 0.010, h - rs * np.sqrt(2) - gap, h - 0.3 * rs)
    head_block = _v_block(z_st - z_mid, HEAD_BLOCK_HALF, 1.12 * Rh + 0.008, h - Rh * np.sqrt(2) - gap, h - 0.3 * Rh)
    stand_pieces = stem_block + head_block
    stand = Part("flower_stand", union(stand_pieces), STAND_MASS, 0.8, (0.55, 0.40, 0.25, 1.0), tuple(stand_pieces))

    sym = Symmetry.from_annotation({"rotation": {"z": 0}})
    return ObjectPair(
        task="flower",
        shape_seed=shape_seed,
        a=Part("flower", flower_mesh, FLOWER_MASS, 0.8, (0.95, 0.75, 0.10, 1.0), tuple(flower_pieces)),
        b=Part("vase", vase_mesh, VASE_MASS, 0.8, (0.70, 0.35, 0.25, 1.0), tuple(vase_pieces)),
        symmetry_a=sym,
        symmetry_b=sym,
        grasps=grasps,
        rest_poses=(RestPose(T_support_a, stand),),
        insertion_axis=np.array([0.0, 0.0, -1.0]),
        features=FlowerFeatures(rim_z=H, neck_inner_radius=p["neck_inner_radius"], neck_bottom_z=neck_bottom, stem_bottom_z=z_sb,
                                head_bottom_z=z_st - c),
        params={**p, "stem_length": L},
    )
