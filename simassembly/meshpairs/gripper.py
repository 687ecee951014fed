"""The space the Robotiq 2F-85 takes around a grasp, as boxes in the TCP frame, for grasp and clearance checks.

TCP frame (docs/design.md, "Frames and conventions"): origin midway between the pads' inner faces, +z the
approach, +y the closing line, x = y x z. The boxes bound the gripper's collision geoms at every opening
(measured on the robot model; ``tests/test_meshpairs_annotations.py`` checks them against the compiled model):
on each side of the closing line a fingertip (pad and inner finger, as wide as the pad) and the finger
behind it (outer finger and knuckles), the palm (inner knuckles and the base's neck behind the pads), the
base's round body and the wrist behind it.

The fingers swing on an arc: as the gripper opens from a 13 mm gap to fully open the pads slide back along
the approach by 14 mm (:func:`pad_centre_z`, from the model's kinematics). So the pads' face at a grasp's
opening is known (:func:`contact_band`, where a contact is trusted), and the fingertips reach furthest
ahead of the TCP at the grasp itself, less far at every wider opening the gripper passes on its way in
(:func:`finger_reach`). Lengths in metres.
"""

from __future__ import annotations

import numpy as np

from ..hardware import GRIPPER_MAX_OPENING, OPENING_TABLE_GAP, OPENING_TABLE_PAD_Z, PAD_HALF_LENGTH, PAD_HALF_WIDTH

FINGER_HALF_X = 0.0135  # outer finger half-width across the closing line (behind the fingertip)
FINGER_Z0 = -0.100  # the knuckles' far end behind the TCP
TIP_HALF_X = PAD_HALF_WIDTH + 0.0005  # the fingertip (pad, inner finger) half-width across the closing line
TIP_Z0 = -0.024  # the fingertip section starts here: the outer finger ends 24.5 mm behind the TCP at every opening
PAD_EDGE = 0.002  # [m] a contact this far inside the pad's edge still lies on the pad (its rounding, the pad's give)
FINGER_OUTER_Y = 0.075  # the fingers' outer side at full opening
FINGER_THICKNESS = 0.032  # pad inner face to the finger's outer side, closed on a part
PALM_HALF_X, PALM_HALF_Y, PALM_Z = 0.020, 0.057, (-0.110, -0.018)  # inner knuckles and the base's neck behind the pads
BASE_HALF, BASE_Z = 0.038, (-0.150, -0.110)  # the gripper base's round body
WRIST_HALF, WRIST_Z = 0.045, (-0.300, -0.150)  # the arm's wrist behind the gripper base
CONTACT_HALF_X = PAD_HALF_WIDTH - PAD_EDGE  # a contact this far off the pad's centre line still lies on the pad
APPROACH_OPEN_MARGIN = 0.025  # the planner opens to width + this before closing (PlannerConfig.grasp_open_margin)
MAX_GRASP_WIDTH = GRIPPER_MAX_OPENING - 0.010  # leave the pads 5 mm a side to open past the part
MIN_GRASP_WIDTH = 0.004  # the executor calls a grasp missed below 2 mm of pad gap


def open_width(width: float) -> float:
    """The pad gap [m] the planner opens to before closing on a part ``width`` wide."""
    return min(width + APPROACH_OPEN_MARGIN, GRIPPER_MAX_OPENING)


def pad_centre_z(width: float) -> float:
    """Where the pads' centre sits along the TCP's approach axis [m] at a pad gap of ``width`` [m]."""
    return float(np.interp(float(width), OPENING_TABLE_GAP[::-1], OPENING_TABLE_PAD_Z[::-1]))


def contact_band(width: float, widest: float | None = None) -> tuple[float, float]:
    """The span (z0, z1) [m] along the approach in which a contact lies on both pads, :data:`PAD_EDGE` inside their
    ends, at every pad gap from ``width`` to ``widest`` (default ``width``)."""
    w1 = width if widest is None else widest
    gaps = np.r_[width, w1, OPENING_TABLE_GAP[(OPENING_TABLE_GAP > width) & (OPENING_TABLE_GAP < w1)]]
    centres = np.interp(gaps, OPENING_TABLE_GAP[::-1], OPENING_TABLE_PAD_Z[::-1])
    return float(centres.max()) - PAD_HALF_LENGTH + PAD_EDGE, float(centres.min()) + PAD_HALF_LENGTH - PAD_EDGE


def finger_reach(width: float) -> float:
    """How far ahead of the TCP [m] the fingertips reach at a pad gap of ``width`` [m] or any wider one: the
    gripper opens wider on its way in and closes to ``width``, and the pads reach furthest near a 10 mm gap."""
    wider = OPENING_TABLE_PAD_Z[OPENING_TABLE_GAP > width]
    return max(pad_centre_z(width), float(wider.max()) if len(wider) else -np.inf) + PAD_HALF_LENGTH


def opening_bands(max_shift: float = 0.003) -> list[tuple[float, float]]:
    """Ranges of pad gap [MIN_GRASP_WIDTH, MAX_GRASP_WIDTH] split so that within each the pads' centre moves at
    most ``max_shift`` [m] along the approach: grasp searches take one :func:`contact_band` per range."""
    grid = np.linspace(MIN_GRASP_WIDTH, MAX_GRASP_WIDTH, 200)
    z = np.interp(grid, OPENING_TABLE_GAP[::-1], OPENING_TABLE_PAD_Z[::-1])
    bands, start = [], 0
    for i in range(1, len(grid)):
        if z[start : i + 1].max() - z[start : i + 1].min() > max_shift:
            bands.append((float(grid[start]), float(grid[i - 1])))
            start = i - 1
    bands.append((float(grid[start]), float(grid[-1])))
    return bands


def envelope_boxes(width: float, reach: float | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Axis-aligned boxes (lo, hi) in the TCP frame that the gripper may fill while it opens from ``width`` [m]
    to fully open: both fingertips and fingers, the palm and the wrist. A part held at ``width`` lies between the
    fingers. ``reach``: the fingertips' far end (default :func:`finger_reach` of ``width``)."""
    half = 0.5 * width
    tip = finger_reach(width) if reach is None else reach
    fx, tx, z0 = FINGER_HALF_X, TIP_HALF_X, FINGER_Z0
    return [
        (np.array([-tx, half, TIP_Z0]), np.array([tx, FINGER_OUTER_Y, tip])),  # +y fingertip
        (np.array([-tx, -FINGER_OUTER_Y, TIP_Z0]), np.array([tx, -half, tip])),  # -y fingertip
        (np.array([-fx, half, z0]), np.array([fx, FINGER_OUTER_Y, TIP_Z0])),  # +y finger
        (np.array([-fx, -FINGER_OUTER_Y, z0]), np.array([fx, -half, TIP_Z0])),  # -y finger
        (np.array([-PALM_HALF_X, -PALM_HALF_Y, PALM_Z[0]]), np.array([PALM_HALF_X, PALM_HALF_Y, PALM_Z[1]])),
        (np.array([-BASE_HALF, -BASE_HALF, BASE_Z[0]]), np.array([BASE_HALF, BASE_HALF, BASE_Z[1]])),
        (np.array([-WRIST_HALF, -WRIST_HALF, WRIST_Z[0]]), np.array([WRIST_HALF, WRIST_HALF, WRIST_Z[1]])),
    ]


def points_in_envelope(points_tcp: np.ndarray, width: float, margin: float = 0.0) -> np.ndarray:
    """(N,) bool: which points (TCP frame [m]) the gripper around a ``width`` grasp could touch (boxes grown by
    ``margin``)."""
    p = np.asarray(points_tcp, float).reshape(-1, 3)
    boxes = envelope_boxes(width)
    lo = np.array([b[0] for b in boxes]) - margin  # (7,3)
    hi = np.array([b[1] for b in boxes]) + margin
    x, y, z = p[:, 0:1], p[:, 1:2], p[:, 2:3]  # per-axis columns against all boxes at once: one pass, no (N,7,3)
    inside = (x >= lo[:, 0]) & (x <= hi[:, 0]) & (y >= lo[:, 1]) & (y <= hi[:, 1]) & (z >= lo[:, 2]) & (z <= hi[:, 2])
    return inside.any(axis=1)


def envelope_corners(width: float, reach: float | None = None) -> np.ndarray:
    """The corners (56,3) of :func:`envelope_boxes`, TCP frame: their lowest point bounds the gripper's reach. The
    first 32 are the fingertips' and fingers' (8 per box: +y tip, -y tip, +y finger, -y finger)."""
    out = []
    for lo, hi in envelope_boxes(width, reach):
        out += [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    return np.array(out)
