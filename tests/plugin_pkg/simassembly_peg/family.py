"""Peg: a rectangular peg (A) into the hole of a block (B), a family from outside simassembly.

Shape (canonical assembled frame, metres): B is a block standing on z=0, ``2 block_half_x`` (x) x
``2 block_half_y`` (y) x ``block_height`` (z), its vertical edges chamfered by ``BLOCK_CHAMFER``, with one
centred rectangular hole from the top, ``hole_depth`` deep (closed bottom), ``clearance`` wider than the peg
on every side. A is a peg ``2 peg_half_x`` x ``2 peg_half_y`` x ``peg_height``, its bottom edges chamfered by
``PEG_CHAMFER`` (the lead-in); assembled, it stands on the hole's floor.

Exact convex pieces: the block's floor slab and the four walls round the hole; the peg is convex (itself).

Parameter keys ([lo, hi], metres): ``block_half_x``, ``block_half_y``, ``block_height``, ``hole_depth``,
``clearance`` (per side, peg to hole wall), ``peg_half_x``, ``peg_half_y``, ``peg_height`` (at least the hole's
depth plus what the grasp needs above the block: ``TCP_BELOW_TOP`` + the pad's half length + ``PAD_ABOVE_BLOCK``).

Grasps: from above, TCP ``TCP_BELOW_TOP`` below the peg's top on its axis, closing across y (width = the peg's
y extent) or across x. Rest pose: the peg upright on the table.

Success (``[success]`` beyond the generic pose tolerance): the peg's four bottom corners inside the hole's
footprint and the highest of them at least ``min_inserted_fraction`` of the hole's depth below the block top.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from simassembly.errors import ConfigError
from simassembly.families import Family, Grasp, ObjectPair, Part, RestPose
from simassembly.families.primitives import chamfered_rect, hull, pocketed_prism, top_down_rotation
from simassembly.geometry import Symmetry, make_pose, transform_points
from simassembly.hardware import GRIPPER_MAX_OPENING, PAD_HALF_LENGTH

BLOCK_CHAMFER = 0.004  # [m]
PEG_CHAMFER = 0.0015  # [m] the peg's bottom edges: a lead-in into the hole
MIN_FLOOR, MIN_WALL = 0.008, 0.010  # the block's floor under the hole and its walls beside it [m]
TCP_BELOW_TOP = 0.012  # [m]
PAD_ABOVE_BLOCK = 0.008  # pads' lowest point above the block top when the peg is in [m]
BLOCK_MASS, PEG_MASS = 1.0, 0.04  # [kg]: a hardwood block, a 25 x 22 x 80 mm beech peg


@dataclass(frozen=True)
class PegFeatures:
    """Lengths of one block + peg in the canonical frame [m]."""

    hole_top_z: float  # the block's top
    hole_floor_z: float
    hole_half_x: float
    hole_half_y: float
    peg_bottom_corners: tuple[tuple[float, float, float], ...]  # the peg's four lowest corners (its bounding box's), A's frame


@dataclass(frozen=True)
class PegCriteria:
    min_inserted_fraction: float  # of the hole's depth, the peg's bottom below the block top


class Peg(Family):
    name = "peg"
    shape_keys = ("block_half_x", "block_half_y", "block_height", "hole_depth", "clearance", "peg_half_x", "peg_half_y",
                  "peg_height")
    Features = PegFeatures
    Criteria = PegCriteria

    def generate(self, params: Mapping[str, float], shape_seed: int) -> ObjectPair:
        return _generate(dict(params), shape_seed)

    def check(self, T_b_a: np.ndarray, pair: ObjectPair, criteria: PegCriteria) -> str | None:
        f: PegFeatures = pair.features
        c = transform_points(T_b_a, np.array(f.peg_bottom_corners))
        inside = bool(np.all(np.abs(c[:, 0]) <= f.hole_half_x) and np.all(np.abs(c[:, 1]) <= f.hole_half_y))
        depth = f.hole_top_z - float(c[:, 2].max())  # the highest bottom corner below the block top
        if not inside or depth < criteria.min_inserted_fraction * (f.hole_top_z - f.hole_floor_z):
            return (f"peg_not_in_hole: bottom {'inside' if inside else 'outside'} the hole, {depth * 1000:.1f} mm below the top "
                    f"of a {(f.hole_top_z - f.hole_floor_z) * 1000:.1f} mm hole")
        return None


def _generate(p: dict[str, float], shape_seed: int) -> ObjectPair:
    """One block + peg pair from its sampled parameters."""
    bx, by, hb, depth, c = p["block_half_x"], p["block_half_y"], p["block_height"], p["hole_depth"], p["clearance"]
    px, py, ph = p["peg_half_x"], p["peg_half_y"], p["peg_height"]
    hx, hy = px + c, py + c
    floor_z = hb - depth
    if floor_z < MIN_FLOOR or hx > bx - MIN_WALL or hy > by - MIN_WALL:
        raise ConfigError(f"peg: a {2 * hx * 1000:.0f} x {2 * hy * 1000:.0f} x {depth * 1000:.0f} mm hole does not fit a "
                          f"{2 * bx * 1000:.0f} x {2 * by * 1000:.0f} x {hb * 1000:.0f} mm block with {MIN_WALL * 1000:.0f} mm walls "
                          f"and a {MIN_FLOOR * 1000:.0f} mm floor")
    if ph - depth < TCP_BELOW_TOP + PAD_HALF_LENGTH + PAD_ABOVE_BLOCK:
        raise ConfigError(f"peg: a {ph * 1000:.0f} mm peg in a {depth * 1000:.0f} mm hole leaves the pads no room above the block")
    if 2 * max(px, py) > GRIPPER_MAX_OPENING - 0.02:
        raise ConfigError(f"peg: a {2 * max(px, py) * 1000:.0f} mm peg leaves the 2F-85 no opening margin")

    block_mesh, block_pieces = pocketed_prism(chamfered_rect(bx, by, BLOCK_CHAMFER), hb, hx, hy, depth)
    k = PEG_CHAMFER
    corners = [(x, y) for x in (-1, 1) for y in (-1, 1)]
    peg_mesh = hull([(sx * (px - k), sy * (py - k), floor_z) for sx, sy in corners]
                    + [(sx * px, sy * py, z) for sx, sy in corners for z in (floor_z + k, floor_z + ph)])

    z_tcp = floor_z + ph - TCP_BELOW_TOP
    grasps = (Grasp(make_pose(top_down_rotation(0.0), [0.0, 0.0, z_tcp]), 2 * py),
              Grasp(make_pose(top_down_rotation(0.5 * np.pi), [0.0, 0.0, z_tcp]), 2 * px))
    sym = Symmetry.from_annotation({"mirror": ["x", "y"]})
    bottom = tuple((float(sx * px), float(sy * py), float(floor_z)) for sx, sy in corners)
    return ObjectPair(
        task="peg",
        shape_seed=shape_seed,
        a=Part("peg", peg_mesh, PEG_MASS, 0.8, (0.85, 0.55, 0.20, 1.0), (peg_mesh,)),
        b=Part("block", block_mesh, BLOCK_MASS, 0.7, (0.45, 0.55, 0.70, 1.0), tuple(block_pieces)),
        symmetry_a=sym,
        symmetry_b=sym,
        grasps=grasps,
        rest_poses=(RestPose(make_pose(translation=[0.0, 0.0, -floor_z])),),
        insertion_axis=np.array([0.0, 0.0, -1.0]),
        features=PegFeatures(hole_top_z=hb, hole_floor_z=floor_z, hole_half_x=hx, hole_half_y=hy, peg_bottom_corners=bottom),
        params=p,
    )
