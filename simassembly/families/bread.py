"""Bread: a bread slice (A) into the slot of a toaster (B).

Shape (canonical assembled frame, metres): B is a toaster standing on z=0:
a box ``toaster_length`` (x) x ``toaster_width`` (y) x ``toaster_height``
(z) with its vertical edges chamfered by ``corner_chamfer``, and ONE centred
slot pocket from the top (closed bottom): half-length = bread_width/2 +
``slot_clearance_x``, half-width = bread_thickness/2 + ``slot_clearance_y``,
depth ``slot_depth`` (lowered where needed so the pads of a grasp near the
bread's top stay >= 8 mm above the toaster top when the slice is in).
A is a slice ``bread_width`` (x) x ``bread_thickness`` (y) x
``bread_height`` (z): flat bottom (2 mm chamfered corners), straight sides
and a semi-elliptical crust on top, ``crust_height`` high; it stands in the
slot, bottom on the slot floor.

Exact convex pieces: toaster = floor slab + 4 walls round the slot; the slice
is convex (itself).

Parameter keys ([lo, hi], metres): ``toaster_length``, ``toaster_width``,
``toaster_height``, ``corner_chamfer``, ``slot_clearance_x``,
``slot_clearance_y``, ``slot_depth``, ``bread_width``, ``bread_thickness``,
``bread_height``, ``crust_height``, ``rack_depth`` (slice depth in the rest
stand's slot).

Grasp: from above on the top edge, TCP z = canonical -z, TCP y = canonical y
(across the thickness), TCP at x=0 11 mm below the top; width = thickness.
Rest pose: the slice upright in a rack (a block with a slot, 1.5 mm clearance
per side, the slice ``rack_depth`` deep in it).

Success: the slice's bottom corners inside the slot's footprint and at least
``min_inserted_fraction`` of its height below the slot top.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..geometry import Symmetry, make_pose, transform_points
from ..hardware import PAD_HALF_LENGTH
from .base import Family, Grasp, ObjectPair, Part, RestPose
from .primitives import chamfered_rect, pocketed_prism, prism, top_down_rotation
from .registry import register_family

TCP_BELOW_TOP = 0.011  # [m]
PAD_ABOVE_TOASTER = 0.0085  # pads' lowest point above the toaster top when inserted [m]
RACK_CLEARANCE, RACK_FLOOR, RACK_RIM = 0.0015, 0.005, 0.015  # [m]
TOASTER_MASS, BREAD_DENSITY, STAND_MASS = 1.5, 250.0, 0.5  # [kg], [kg/m^3], [kg]


def _bottom_corners(mesh) -> tuple[tuple[float, float, float], ...]:
    """The four corners of the slice's bounding box at its bottom face (A's frame) [m]."""
    lo, hi = mesh.bounds
    return tuple((float(x), float(y), float(lo[2])) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]))


def _slice_outline(width: float, height: float, crust: float) -> np.ndarray:
    """Convex (x, z) outline of the slice, bottom at z=0."""
    hw, ch = 0.5 * width, 0.002
    t = np.linspace(0.0, np.pi, 15)
    top = np.stack([hw * np.cos(t), height - crust + crust * np.sin(t)], 1)
    return np.concatenate([[[-hw + ch, 0.0], [hw - ch, 0.0], [hw, ch]], top, [[-hw, ch]]])


@dataclass(frozen=True)
class BreadFeatures:
    """Lengths of one toaster + slice in the canonical frame [m]."""

    slot_top_z: float
    slot_floor_z: float
    slot_half_x: float
    slot_half_y: float
    bread_height: float
    bread_top_z: float
    bread_bottom_corners: tuple[tuple[float, float, float], ...]  # the slice's four lowest corners, A's frame


@dataclass(frozen=True)
class BreadCriteria:
    min_inserted_fraction: float  # of the slice's height, below the slot top


@register_family
class Bread(Family):
    name = "bread"
    shape_keys = ("toaster_length", "toaster_width", "toaster_height", "corner_chamfer", "slot_clearance_x", "slot_clearance_y",
                  "slot_depth", "bread_width", "bread_thickness", "bread_height", "crust_height", "rack_depth")
    Features = BreadFeatures
    Criteria = BreadCriteria

    def generate(self, params: Mapping[str, float], shape_seed: int) -> ObjectPair:
        return _generate(dict(params), shape_seed)

    def check(self, T_b_a: np.ndarray, pair: ObjectPair, criteria: BreadCriteria) -> str | None:
        f: BreadFeatures = pair.features
        c = transform_points(T_b_a, np.array(f.bread_bottom_corners))
        inside = np.all(np.abs(c[:, 0]) <= f.slot_half_x) and np.all(np.abs(c[:, 1]) <= f.slot_half_y)
        depth = f.slot_top_z - float(c[:, 2].max())  # how far the highest bottom corner is below the slot top
        if not inside or depth < criteria.min_inserted_fraction * f.bread_height:
            return f"bread_not_in_slot: bottom {'inside' if inside else 'outside'} the slot, {depth * 1000:.0f} mm below its top"
        return None


def _generate(p: dict[str, float], shape_seed: int) -> ObjectPair:
    """One toaster + bread slice pair from its sampled parameters."""
    Ht, bw, bt, bh = p["toaster_height"], p["bread_width"], p["bread_thickness"], p["bread_height"]
    depth = min(p["slot_depth"], bh - TCP_BELOW_TOP - PAD_HALF_LENGTH - PAD_ABOVE_TOASTER)
    hx, hy = 0.5 * bw + p["slot_clearance_x"], 0.5 * bt + p["slot_clearance_y"]
    floor_z = Ht - depth
    footprint = chamfered_rect(0.5 * p["toaster_length"], 0.5 * p["toaster_width"], p["corner_chamfer"])
    toaster_mesh, toaster_pieces = pocketed_prism(footprint, Ht, hx, hy, depth)

    outline = _slice_outline(bw, bh, p["crust_height"]) + [0.0, floor_z]
    bread_mesh = prism(outline[:, ::-1], -0.5 * bt, 0.5 * bt, axis="y")  # axis y takes (z, x)
    bread_mass = float(np.clip(BREAD_DENSITY * bread_mesh.volume, 0.03, 0.05))

    rhx, rhy, rd = 0.5 * bw + RACK_CLEARANCE, 0.5 * bt + RACK_CLEARANCE, p["rack_depth"]
    rack_mesh, rack_pieces = pocketed_prism(
        chamfered_rect(rhx + RACK_RIM, rhy + RACK_RIM + 0.005, 0.003), RACK_FLOOR + rd, rhx, rhy, rd
    )
    stand = Part("bread_rack", rack_mesh, STAND_MASS, 0.8, (0.55, 0.40, 0.25, 1.0), tuple(rack_pieces))
    T_support_a = make_pose(translation=[0.0, 0.0, RACK_FLOOR - floor_z])

    grasp = Grasp(make_pose(top_down_rotation(0.0), [0.0, 0.0, floor_z + bh - TCP_BELOW_TOP]), bt)
    sym = Symmetry.from_annotation({"mirror": ["x", "y"]})
    return ObjectPair(
        task="bread",
        shape_seed=shape_seed,
        a=Part("bread", bread_mesh, bread_mass, 0.9, (0.85, 0.65, 0.35, 1.0), (bread_mesh,)),
        b=Part("toaster", toaster_mesh, TOASTER_MASS, 0.7, (0.75, 0.76, 0.80, 1.0), tuple(toaster_pieces)),
        symmetry_a=sym,
        symmetry_b=sym,
        grasps=(grasp,),
        rest_poses=(RestPose(T_support_a, stand),),
        insertion_axis=np.array([0.0, 0.0, -1.0]),
        features=BreadFeatures(slot_top_z=Ht, slot_floor_z=floor_z, slot_half_x=hx, slot_half_y=hy, bread_height=bh,
                               bread_top_z=floor_z + bh, bread_bottom_corners=_bottom_corners(bread_mesh)),
        params={**p, "slot_depth": depth},
    )
