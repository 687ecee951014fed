"""Plug: a plug (A) into a wall socket (B).

Shape (canonical assembled frame, metres): the wall is the plane y=0. B is a
socket plate ``socket_size`` wide (x) and ``socket_aspect`` times as tall (z), centred on x=z=0 (a
face plate, taller than wide as real ones are: a square plate left the in-plane turn to the hole
pair alone, a few percent of the points a camera sees), and
``socket_thickness`` deep (y from 0 to the face at ``socket_face_y``;
raised where needed to keep >= 3 mm behind the holes), with two rectangular
blind holes at x = +-pin_spacing/2 whose section is the pin's plus
``hole_clearance`` per side and whose depth is ``pin_length +
hole_extra_depth``. A is a plug: a body (``body_width`` along x,
``body_height`` along z, ``body_length`` along y, its y-parallel edges
chamfered by ``body_chamfer``), front face on the socket face, and two flat
pins (``pin_width`` along x, ``pin_thickness`` along z, ``pin_length``
long) along -y, flat in the xy plane (wide along x, so a turn about the
pins' axis jams them), fully in the holes, their tips tapered by ``pin_chamfer``
per side over the last 1.5 mm. B is static (fixed to the wall).

Each hole has a counterbore ``LIP`` wider and ``FACE_LAYER`` deep (a lead-in), ``ENTRY_DEPTH`` of
full clearance, then contact leaves above and below the pin (``LEAF_CLEARANCE`` per side, a
``LEAF_RAMP`` lead-in) that hold a seated plug level as a receptacle's springs do.

Exact convex pieces: socket = back slab + hole walls (7 boxes round the holes, friction 0.8) +
the leaves + a 1.5 mm face layer cut in a grid: smooth (0.35, and that friction decides its contacts) within
``SMOOTH_MARGIN`` of the holes, where pin tips slide during a search insertion, ordinary (0.8) beyond,
where the plug's body rests and holds it level once seated; plug = body + 2 pins (0.8).

Parameter keys ([lo, hi], metres unless noted): ``socket_size``, ``socket_aspect`` (height / width, 1),
``socket_thickness``,
``pin_thickness``, ``pin_width``, ``pin_length``, ``pin_spacing``
(centre to centre), ``hole_clearance``, ``hole_extra_depth``,
``pin_chamfer``, ``body_width``, ``body_height``, ``body_length``,
``body_chamfer``.

Grasp: from above on the body, TCP z = canonical -z, TCP y = canonical x
(closing across the body width), TCP ``GRASP_BEHIND_MIDDLE`` behind the body's
middle along y (towards its back, the pads no farther back than the back face)
and at a height that puts the pads' lowest point 5 mm above the body's bottom;
width = body width. Behind the middle because the hand is what comes nearest
the wall: at a grasp on the middle the gripper clears the wall by about 8 mm
at the seat, so a plug that sits a few mm farther back in the hand than
estimated cannot be pushed home (docs/notes/insertion.md, "The plug's grasp and the wall").
Rest pose: the plug on the table as oriented canonically (body bottom on
z=0, pins horizontal in the air), no stand.

Success: both pin tips within ``pin_lateral_slack_mm`` of their holes' footprint and inside the holes
to at least ``min_pin_depth_fraction`` of the pin length.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import trimesh

from ..geometry import Symmetry, make_pose, transform_points
from ..hardware import PAD_HALF_LENGTH, PAD_HALF_WIDTH
from .base import Family, Grasp, ObjectPair, Part, PlanOutline, RestPose
from .primitives import box, chamfered_rect, difference, hull, prism, top_down_rotation, union
from .registry import register_family

TAPER_LENGTH = 0.0015  # [m]
PIN_EMBED = 0.002  # pins start this deep inside the body (clean union) [m]
BACK_MIN = 0.003  # socket material behind the holes [m]
PAD_ABOVE_BOTTOM = 0.005  # [m]
GRASP_BEHIND_MIDDLE = 0.010  # [m] the grasp's centre behind the body's middle (away from the pins), at most to the back face
PLUG_MASS, SOCKET_MASS = 0.06, 0.2  # [kg]
# friction: the socket's smooth face layer (0.35, geom priority 1 so it decides every contact on the face:
# pin tips slide over it in a search) and everything else at 0.8 (pins in the hole walls, plug on the table)
FACE_FRICTION, GRIP_FRICTION = 0.35, 0.8
FACE_LAYER = 0.0015  # [m]
SMOOTH_MARGIN = 0.009  # [m] the smooth zone reaches this far beyond the holes (the search radius)
LIP = 0.001  # [m] each hole's counterbore: this much wider than the hole, FACE_LAYER deep
ENTRY_DEPTH = 0.003  # [m] of full hole clearance below the counterbore, before the contact leaves
LEAF_CLEARANCE = 0.00005  # [m] per side between a leaf and the pin's flat face
LEAF_RAMP = 0.0015  # [m] the leaves' lead-in


def _pin(x_c: float, hx: float, hz: float, y_root: float, y_tip: float, chamfer: float) -> trimesh.Trimesh:
    """A flat pin from ``y_root`` down to ``y_tip`` (< y_root), its tip tapered."""
    corners = lambda dx, dz, y: [[x_c + sx * dx, y, sz * dz] for sx in (-1, 1) for sz in (-1, 1)]  # noqa: E731
    return hull(
        np.array(corners(hx, hz, y_root) + corners(hx, hz, y_tip + TAPER_LENGTH) + corners(hx - chamfer, hz - chamfer, y_tip))
    )


@dataclass(frozen=True)
class PlugFeatures:
    """Lengths of one socket + plug in the canonical frame [m]."""

    socket_face_y: float
    pin_length: float
    hole_depth: float
    pin_half_x: float
    pin_half_z: float
    pin_offset_x: float  # each pin's centre from x = 0
    hole_half_x: float
    hole_half_z: float


@dataclass(frozen=True)
class PlugCriteria:
    min_pin_depth_fraction: float  # of the pin length, inside its hole
    pin_lateral_slack: float = field(metadata={"unit": "mm"})  # [m] a tip's allowance beyond the pin's footprint


@register_family
class Plug(Family):
    name = "plug"
    shape_keys = ("socket_size", "socket_aspect", "socket_thickness", "pin_thickness", "pin_width", "pin_length", "pin_spacing",
                  "hole_clearance", "hole_extra_depth", "pin_chamfer", "body_width", "body_height", "body_length", "body_chamfer")
    Features = PlugFeatures
    Criteria = PlugCriteria

    def generate(self, params: Mapping[str, float], shape_seed: int) -> ObjectPair:
        return _generate(dict(params), shape_seed)

    def check(self, T_b_a: np.ndarray, pair: ObjectPair, criteria: PlugCriteria) -> str | None:
        f: PlugFeatures = pair.features
        # pin tips in A's frame: at the front face minus the pin length, both sides of the centre
        tips = transform_points(T_b_a, np.array([[sx * f.pin_offset_x, f.socket_face_y - f.pin_length, 0.0] for sx in (-1.0, 1.0)]))
        depth = f.socket_face_y - tips[:, 1]  # inside the holes along -y
        slack = criteria.pin_lateral_slack
        lateral_ok = np.all(np.abs(np.abs(tips[:, 0]) - f.pin_offset_x) <= f.pin_half_x + slack) and np.all(
            np.abs(tips[:, 2]) <= f.pin_half_z + slack)
        if not lateral_ok or np.any(depth < criteria.min_pin_depth_fraction * f.pin_length):
            return f"pins_not_inserted: pin depths {depth.min() * 1000:.1f}/{depth.max() * 1000:.1f} mm of {f.pin_length * 1000:.0f} mm"
        return None

    def plan_outline(self, shape_ranges: Mapping[str, tuple[float, float]]) -> PlanOutline:
        """From above, the plug on the table is its body's rectangle (pins beyond its front face, often unseen): sides
        along canonical x (width) and y (length, the pins' axis), mirror-symmetric about x = 0. Its length side is
        never the shorter when the shortest body is at least as long as the widest is wide."""
        return PlanOutline(side_axis=1, side_is_long=shape_ranges["body_length"][0] >= shape_ranges["body_width"][1],
                           centred=True)


@dataclass(frozen=True)
class _SocketDims:
    """The socket's sizes [m], from the sampled parameters: the plate spans x in [-s, s], y in [0, ts], z in [-h, h];
    its face is y = ts; the holes (half-sizes hx, hz, depth hd) are centred at x = -o and x = o, z = 0."""

    s: float
    h: float
    ts: float
    o: float
    hx: float
    hz: float
    hd: float
    pz: float  # a pin's half-thickness

    @property
    def y0(self) -> float:
        """The holes' floor."""
        return self.ts - self.hd


def _leaves(d: _SocketDims) -> list[trimesh.Trimesh]:
    """Contact leaves: inside each hole, past the entry, the walls above and below close in to LEAF_CLEARANCE per
    side of the pin's flat faces (a receptacle's springs: they hold a seated plug level), with a lead-in ramp; the
    entry keeps the full hole clearance."""
    yd = d.ts - FACE_LAYER - ENTRY_DEPTH
    hz_t = min(d.pz + LEAF_CLEARANCE, d.hz)
    leaves = []
    for xc in (-d.o, d.o):
        for sg in (-1, 1):
            pts = [[xc + dx, y, sg * zz] for dx in (-d.hx, d.hx) for y, zz in
                   ((d.y0, d.hz), (d.y0, hz_t), (yd - LEAF_RAMP, hz_t), (yd - LEAF_RAMP, d.hz), (yd, d.hz))]
            leaves.append(hull(np.array(pts)))
    return leaves


def _face_layer(d: _SocketDims, cols: list[float]) -> tuple[list[trimesh.Trimesh], list[float], list[int]]:
    """(boxes, friction, priority) of the socket's face layer: smooth (its friction wins its contacts) where the pin
    tips slide during a search, the plate's ordinary face further out, where the plug's body rests and holds it level
    once seated; no box over a hole or its counterbore."""
    s, h, o, hx, hz = d.s, d.h, d.o, d.hx, d.hz
    yf = d.ts - FACE_LAYER
    xin, zin = min(o + hx + SMOOTH_MARGIN, s), min(hz + SMOOTH_MARGIN, h)
    lip_x = [xc + sg * (hx + LIP) for xc in (-o, o) for sg in (-1, 1)]
    xs = sorted({-s, -xin, *cols[1:-1], *(x for x in lip_x if abs(x) < s), xin, s})
    zs = sorted({-h, -zin, -hz - LIP, -hz, hz, hz + LIP, zin, h})
    boxes, friction, priority = [], [], []
    for xa, xb in zip(xs[:-1], xs[1:], strict=False):
        for za, zb in zip(zs[:-1], zs[1:], strict=False):
            xm, zm = 0.5 * (xa + xb), 0.5 * (za + zb)
            if abs(zm) < hz and any(abs(xm - xc) < hx for xc in (-o, o)):
                continue  # a hole
            if abs(zm) < hz + LIP and any(abs(xm - xc) < hx + LIP for xc in (-o, o)):
                continue  # the counterbore: an inserted pin bears on the gripping hole walls below it
            smooth = abs(xm) < xin and abs(zm) < zin
            boxes.append(box([xa, yf, za], [xb, d.ts, zb]))
            friction.append(FACE_FRICTION if smooth else GRIP_FRICTION)
            priority.append(1 if smooth else 0)
    return boxes, friction, priority


def _socket(d: _SocketDims) -> tuple[trimesh.Trimesh, list[trimesh.Trimesh], list[float], list[int]]:
    """(mesh, collision pieces, each piece's friction, each piece's priority) of the socket: the plate minus two
    blind holes with their counterbores, exact boxes, and the contact leaves inside the holes."""
    s, h, ts, o, hx, hz = d.s, d.h, d.ts, d.o, d.hx, d.hz
    plate = box([-s, 0.0, -h], [s, ts, h])
    holes = [box([xc - hx, ts - d.hd, -hz], [xc + hx, ts + 0.01, hz]) for xc in (-o, o)]
    holes += [box([xc - hx - LIP, ts - FACE_LAYER, -hz - LIP], [xc + hx + LIP, ts + 0.01, hz + LIP]) for xc in (-o, o)]
    leaves = _leaves(d)
    mesh = union([difference(plate, holes), *leaves])
    cols = [-s, -o - hx, -o + hx, o - hx, o + hx, s]
    pieces = [box([-s, 0.0, -h], [s, d.y0, h])]
    friction, priority = [GRIP_FRICTION], [0]
    yf = ts - FACE_LAYER
    for i, (xa, xb) in enumerate(zip(cols[:-1], cols[1:], strict=False)):
        spans = [(-h, h)] if i % 2 == 0 else [(-h, -hz), (hz, h)]  # column between holes / above and below a hole
        pieces += [box([xa, d.y0, za], [xb, yf, zb]) for za, zb in spans]  # hole walls, at the plug's friction
        friction += [GRIP_FRICTION] * len(spans)
        priority += [0] * len(spans)
    pieces += leaves
    friction += [GRIP_FRICTION] * len(leaves)
    priority += [0] * len(leaves)
    face, face_friction, face_priority = _face_layer(d, cols)
    return mesh, pieces + face, friction + face_friction, priority + face_priority


def _generate(p: dict[str, float], shape_seed: int) -> ObjectPair:
    """One socket + plug pair from its sampled parameters."""
    S, L = p["socket_size"], p["pin_length"]
    px, pz = 0.5 * p["pin_width"], 0.5 * p["pin_thickness"]
    o = 0.5 * p["pin_spacing"]
    hx, hz = px + p["hole_clearance"], pz + p["hole_clearance"]
    hd = L + p["hole_extra_depth"]
    ts = max(p["socket_thickness"], hd + BACK_MIN)
    # s: half-width of the plate (x); h: its half-height (z)
    dims = _SocketDims(s=0.5 * S, h=0.5 * S * p["socket_aspect"], ts=ts, o=o, hx=hx, hz=hz, hd=hd, pz=pz)
    socket_mesh, pieces, friction, priority = _socket(dims)

    # --- plug
    bw, bh, bl = p["body_width"], p["body_height"], p["body_length"]
    body = prism(chamfered_rect(0.5 * bh, 0.5 * bw, p["body_chamfer"]), ts, ts + bl, axis="y")  # axis y takes (z, x)
    pins = [_pin(xc, px, pz, ts + PIN_EMBED, ts - L, p["pin_chamfer"]) for xc in (-o, o)]
    plug_mesh = union([body, *pins])

    z_tcp = -0.5 * bh + PAD_ABOVE_BOTTOM + PAD_HALF_LENGTH
    # behind the body's middle, for room between the hand and the wall (see the module docstring); pads on the body
    y_tcp = ts + min(0.5 * bl + GRASP_BEHIND_MIDDLE, bl - PAD_HALF_WIDTH)
    grasp = Grasp(make_pose(top_down_rotation(np.pi / 2), [0.0, y_tcp, z_tcp]), bw)
    y_c = ts + 0.5 * (bl - L)
    rest = RestPose(make_pose(translation=[0.0, -y_c, 0.5 * bh]))
    sym = Symmetry.from_annotation({"rotation": {"y": 2}})
    return ObjectPair(
        task="plug",
        shape_seed=shape_seed,
        a=Part("plug", plug_mesh, PLUG_MASS, GRIP_FRICTION, (0.12, 0.12, 0.13, 1.0), (body, *pins)),
        b=Part("socket", socket_mesh, SOCKET_MASS, GRIP_FRICTION, (0.95, 0.95, 0.90, 1.0), tuple(pieces),
               piece_friction=tuple(friction), piece_priority=tuple(priority)),
        symmetry_a=sym,
        symmetry_b=sym,
        grasps=(grasp,),
        rest_poses=(rest,),
        insertion_axis=np.array([0.0, -1.0, 0.0]),
        features=PlugFeatures(socket_face_y=ts, pin_length=L, hole_depth=hd, pin_half_x=px, pin_half_z=pz, pin_offset_x=o,
                              hole_half_x=hx, hole_half_z=hz),
        params={**p, "socket_thickness": ts},
    )
