"""Outline refinement: A's pose estimate turned about the vertical until it lines up with A's outline seen from above.

A family may promise what its A looks like from above in every rest pose on the table
(:class:`~simassembly.families.base.PlanOutline`: a rectangle with sides along canonical axes, e.g. the plug's
body). A policy that misreads A's turn on the table (docs/notes/realistic_sensor.md, "What `realistic` costs the plug") then meets
a check in the cloud itself: the sides of the smallest rectangle around the cloud's plan view fix the turn to a
degree or two, up to the rectangle's own symmetry, and the policy's estimate picks among those few directions.
The trial's refine stage (``tasks/refinement.py``) applies it to every policy's estimate before the placement prior
(``RefinementConfig.outline``), with nothing but A's observed cloud and the family's category-level promise
(docs/design.md, "Estimate refinement").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..families import get_family
from ..families.base import PlanOutline
from ..geometry import rot_z
from .initial_pose import TABLE_TOP_Z
from .spec import TaskSpec

#: turns tried for the rectangle's sides [rad]: a quarter turn covers every rectangle, 0.25 deg apart
FIT_ANGLES = np.radians(np.arange(0.0, 90.0, 0.25))
#: the fraction of points left out at each end of a side's extent, so stray points (flying pixels the filters
#: kept, an edge's noise) do not widen the rectangle
TRIM_FRACTION = 0.02
MIN_POINTS = 50  # fewer points than this say too little about an outline; the estimate is kept
#: points within this of a side, and this far from its corners, are that side's own: their line turns the
#: rectangle (the trimmed area is flat within a few degrees of its minimum for a filled face) [m]
SIDE_BAND = 0.003
MIN_SIDE_POINTS = 10
#: a footprint at least this much longer than wide tells its long side from its short one; below it the estimate
#: chooses among all four side directions (measured plug footprints: 1.16-2.0)
MIN_ASPECT = 1.15
#: the estimate's side axis must lie within this of horizontal [rad], or the turn about the vertical does not
#: move it onto a side; the estimate is kept
MAX_SIDE_TILT = np.radians(45.0)
#: a cloud rests on the table when its lowest point lies within this of the table top: the promise is of
#: A at rest, not of a cloud at any pose (trial scans of the plug: -3.8 to +2.9 mm) [m]
ON_TABLE_TOLERANCE = 0.008


#: names what :func:`refine_by_outline` does; the run identity (``eval/spec.py``) of trials it acts on records it, and a change to what it
#: returns must change it, so stored trials of two refinements never mix
OUTLINE_REFINEMENT_VERSION = 1


def task_outline(task: TaskSpec) -> PlanOutline | None:
    """What ``task``'s family promises of A's outline for the task's shape ranges; ``None`` for a family that
    promises none, and for a mesh task (its pairs come from files, not from ranges)."""
    if task.pairs is not None:
        return None
    return get_family(task.family).plan_outline(task.shape_ranges)


@dataclass(frozen=True)
class OutlineFit:
    """The smallest trimmed rectangle around a plan-view cloud (world xy, [m]).

    ``long_direction``: unit xy vector along the longer side (its sign is arbitrary); ``length`` >= ``width``,
    the trimmed extents [m]; ``centre``: the rectangle's centre (world xy, [m]).
    """

    long_direction: np.ndarray
    length: float
    width: float
    centre: np.ndarray

    @property
    def aspect(self) -> float:
        return self.length / self.width if self.width > 0 else float("inf")


def _trimmed_extents(xy: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per angle [rad], the trimmed low and high ends of ``xy`` along the direction (cos, sin) and across it."""
    c, s = np.cos(angles), np.sin(angles)
    along = xy[:, :1] * c + xy[:, 1:] * s  # (N, angles)
    across = -xy[:, :1] * s + xy[:, 1:] * c
    q = (TRIM_FRACTION, 1.0 - TRIM_FRACTION)
    return (*np.quantile(along, q, axis=0), *np.quantile(across, q, axis=0))


def _side_turn(xy: np.ndarray, angle: float, lo_u: float, hi_u: float, lo_v: float, hi_v: float) -> float:
    """The turn [rad] that puts the rectangle at ``angle`` onto the lines of its sides' own points: each side's
    points (within :data:`SIDE_BAND` of it, clear of the corners) give its direction by their principal axis,
    and the turn is the mean of the sides' turns weighted by their points (0 when no side has enough)."""
    u = np.array([np.cos(angle), np.sin(angle)])
    v = np.array([-u[1], u[0]])
    a, b = xy @ u, xy @ v
    turns, weights = [], []
    for coord, other, ends, other_ends, base in ((b, a, (lo_v, hi_v), (lo_u, hi_u), 0.0), (a, b, (lo_u, hi_u), (lo_v, hi_v), 0.5 * np.pi)):
        inner = (other > other_ends[0] + 2 * SIDE_BAND) & (other < other_ends[1] - 2 * SIDE_BAND)
        for end in ends:
            m = inner & (np.abs(coord - end) < SIDE_BAND)
            if m.sum() < MIN_SIDE_POINTS:
                continue
            pts = np.column_stack([a[m], b[m]])
            pts -= pts.mean(axis=0)
            direction = np.linalg.eigh(pts.T @ pts)[1][:, 1]  # along the side, in the rectangle's (u, v) frame
            turns.append((np.arctan2(direction[1], direction[0]) - base + 0.25 * np.pi) % (0.5 * np.pi) - 0.25 * np.pi)
            weights.append(int(m.sum()))
    return float(np.average(turns, weights=weights)) if turns else 0.0


def fit_outline(points_xy: np.ndarray) -> OutlineFit | None:
    """The rectangle around ``points_xy`` ((N, 2) [m]): the one of least area over :data:`FIT_ANGLES`, with
    :data:`TRIM_FRACTION` of the points left out at each end of each side, then turned onto its sides' own
    points (:func:`_side_turn`). ``None`` for fewer than :data:`MIN_POINTS` finite points or a cloud with no
    extent."""
    xy = np.asarray(points_xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < MIN_POINTS or not np.all(np.isfinite(xy)):
        return None
    lo_u, hi_u, lo_v, hi_v = _trimmed_extents(xy, FIT_ANGLES)
    area = (hi_u - lo_u) * (hi_v - lo_v)
    i = int(np.argmin(area))
    if min(hi_u[i] - lo_u[i], hi_v[i] - lo_v[i]) <= 0.0:
        return None
    angle = FIT_ANGLES[i] + _side_turn(xy, FIT_ANGLES[i], lo_u[i], hi_u[i], lo_v[i], hi_v[i])
    lo_u, hi_u, lo_v, hi_v = (float(x[0]) for x in _trimmed_extents(xy, np.array([angle])))
    u_dir, v_dir = np.array([np.cos(angle), np.sin(angle)]), np.array([-np.sin(angle), np.cos(angle)])
    centre = 0.5 * (lo_u + hi_u) * u_dir + 0.5 * (lo_v + hi_v) * v_dir
    if hi_u - lo_u >= hi_v - lo_v:
        return OutlineFit(u_dir, hi_u - lo_u, hi_v - lo_v, centre)
    return OutlineFit(v_dir, hi_v - lo_v, hi_u - lo_u, centre)


def refine_by_outline(cloud_a: np.ndarray, T_world_a: np.ndarray, outline: PlanOutline) -> tuple[np.ndarray, float] | None:
    """``T_world_a`` (A's estimated canonical frame in the world, 4x4) turned about the vertical through the centroid
    of ``cloud_a`` ((N, 3) world points [m]) so that ``outline.side_axis`` runs along a side of the cloud's
    plan-view rectangle: the side direction nearest the estimate's, among the long side's two when the rectangle
    tells its long side and ``outline.side_is_long``, else among all four. With ``outline.centred`` the origin is
    also moved across that side onto the rectangle's centre line. Returns the refined frame and the turn [rad,
    counter-clockwise seen from above]; ``None`` (the estimate stands as given) when the
    cloud does not rest on the table (its lowest point more than :data:`ON_TABLE_TOLERANCE` from the table top), when it
    says too little (:func:`fit_outline`), or when the estimate's side axis is tilted more than
    :data:`MAX_SIDE_TILT` from horizontal.

    The turn is about the cloud's centroid because a network's translation is tied to the cloud's middle: the
    plug network's estimate errs by a turn about that vertical (docs/notes/outline_refinement.md).
    """
    T = np.array(T_world_a, dtype=np.float64)
    cloud = np.asarray(cloud_a, dtype=np.float64)
    side = T[:3, outline.side_axis]
    flat = side[:2]
    if np.linalg.norm(flat) < np.cos(MAX_SIDE_TILT) * np.linalg.norm(side):
        return None
    if cloud.ndim != 2 or cloud.shape[-1] != 3 or not len(cloud) or not np.all(np.isfinite(cloud)):
        return None
    if abs(float(cloud[:, 2].min()) - TABLE_TOP_Z) > ON_TABLE_TOLERANCE:
        return None
    fit = fit_outline(cloud[:, :2])
    if fit is None:
        return None
    long_dir = fit.long_direction
    short_dir = np.array([-long_dir[1], long_dir[0]])
    candidates = [long_dir, -long_dir]
    if not (outline.side_is_long and fit.aspect >= MIN_ASPECT):
        candidates += [short_dir, -short_dir]
    heading = np.arctan2(flat[1], flat[0])
    turns = [(np.arctan2(d[1], d[0]) - heading + np.pi) % (2.0 * np.pi) - np.pi for d in candidates]
    k = int(np.argmin(np.abs(turns)))
    R = rot_z(turns[k])
    pivot = np.array([*cloud[:, :2].mean(axis=0), 0.0])
    T[:3, :3] = R @ T[:3, :3]
    T[:3, 3] = pivot + R @ (T[:3, 3] - pivot)
    if outline.centred:
        d = candidates[k]
        across = np.array([-d[1], d[0]])
        T[:2, 3] += float((fit.centre - T[:2, 3]) @ across) * across
    return T, float(turns[k])
