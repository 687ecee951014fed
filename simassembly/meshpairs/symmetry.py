"""A part's proper-rotation symmetry, found from its mesh (docs/guides/own_objects.md, "Mesh pairs").

Every rotation symmetry of a solid fixes its centre of mass, so candidate axes pass through it: the
inertia's principal axes (a symmetry axis of order >= 3 is the one whose moment differs from the two
equal others; a 2-fold axis is always principal), directions in a degenerate principal plane, and
sphere directions when all three moments agree. A rotation R about an axis through the centre is a
symmetry when the mesh turned by R lies on itself: surface points turned by R (and by R^-1) are within
``tolerance`` of the surface (a k-d tree screen over dense surface samples, then the exact distance to
the triangles). The tolerance is relative to the part's size (:data:`RELATIVE_TOLERANCE` of its bounding
box's diagonal), so a revolved mesh of 32 or 64 facets is continuous and a dozen teeth are 12-fold.

Found per candidate axis: continuous (it holds at several irregular angles), else the largest order n
(up to :data:`MAX_ORDER`) whose 2 pi / n turn holds; then 2-fold flips perpendicular to the main axis.
The result is the largest dihedral-type group (one main axis, continuous or n-fold, plus perpendicular
flips); the polyhedral groups of a cube or a tetrahedron are found only when their axes are the mesh's
coordinate axes (see :func:`detect_symmetry`).

:func:`symmetry_about` re-expresses the group about another origin: the project's
:class:`~simassembly.geometry.Symmetry` is about the canonical origin, so a group element that moves the
origin cannot be one (its elements are dropped, and the caller notes it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..geometry import Symmetry, _close_group, axis_angle_to_matrix, perpendicular_basis
from .surface import SurfaceDistance, sample_surface

RELATIVE_TOLERANCE = 0.005  # of the bounding-box diagonal: how far a turned surface may stand off the original
MIN_TOLERANCE = 0.0003  # [m]
MAX_ORDER = 24  # highest discrete order tried (a finer one counts as continuous)
CONTINUOUS_TEST_ANGLES = (0.3141, 1.1719, 2.4267, 3.5533)  # [rad] irregular: no n-fold symmetry holds at all four
_MOMENT_RTOL = 0.02  # principal moments this close are degenerate
_REF_POINTS, _QUERY_POINTS, _EXACT_POINTS = 20000, 1500, 1500


@dataclass(frozen=True)
class DetectedSymmetry:
    """A part's symmetry about ``centre`` (its centre of mass, in the mesh's frame [m]).

    ``axis``: the main axis (unit) or None; ``order``: 0 for continuous about ``axis``, n >= 2 for n-fold, 1
    for none; ``flips``: unit axes (perpendicular to ``axis``) of 2-fold turns; ``rotations``: the finite
    group they generate (with the continuous part left out), 3x3, identity first; ``tolerance`` [m].
    """

    centre: np.ndarray
    axis: np.ndarray | None = None
    order: int = 1
    flips: tuple[np.ndarray, ...] = ()
    rotations: tuple[np.ndarray, ...] = field(default_factory=lambda: (np.eye(3),))
    tolerance: float = 0.0

    @property
    def continuous(self) -> bool:
        return self.axis is not None and self.order == 0

    def describe(self) -> str:
        """One line for reports, e.g. ``continuous about (0, 0, 1)``, ``2-fold about (0, 1, 0)``."""
        if self.axis is None:
            return "none"
        ax = "(" + ", ".join(f"{v:+.3f}" for v in self.axis) + ")"
        main = f"continuous about {ax}" if self.continuous else f"{self.order}-fold about {ax}"
        if self.flips:
            main += f" + {len(self.flips)} perpendicular 2-fold flip{'s' if len(self.flips) > 1 else ''}"
        return main


class _Tester:
    """Whether a turn about an axis through ``centre`` maps the surface onto itself."""

    def __init__(self, mesh: trimesh.Trimesh, centre: np.ndarray, tolerance: float, seed: int):
        self.centre, self.tolerance = centre, tolerance
        self.ref = sample_surface(mesh, _REF_POINTS, seed).points
        self.query = sample_surface(mesh, _QUERY_POINTS, seed + 1).points
        self.tree = cKDTree(self.ref)
        # the screen's own noise: how far independent samples of the same surface lie from the reference ones
        self.noise = float(np.quantile(self.tree.query(self.query)[0], 0.995))
        self.exact = SurfaceDistance(mesh, seed)

    def holds(self, R: np.ndarray) -> bool:
        for M in (R, R.T):
            q = (self.query - self.centre) @ M.T + self.centre
            d, _ = self.tree.query(q)
            if np.quantile(d, 0.995) > self.noise + self.tolerance:
                return False
        for M in (R, R.T):  # exact distances for the turns that passed the screen
            q = (self.query[:_EXACT_POINTS] - self.centre) @ M.T + self.centre
            if self.exact(q).max() > self.tolerance:
                return False
        return True


def _fibonacci(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], 1)


def _distinct(axes: list[np.ndarray], cos_tol: float = math.cos(math.radians(3))) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    for a in axes:
        a = a / np.linalg.norm(a)
        if all(abs(float(a @ b)) < cos_tol for b in out):
            out.append(a)
    return out


def _candidate_axes(moments: np.ndarray, vectors: np.ndarray) -> list[np.ndarray]:
    """Principal axes first (the distinct one of a degenerate pair leading), then the mesh's coordinate axes,
    then directions in a degenerate plane, or over the sphere when all three moments agree."""
    scale = float(np.max(np.abs(moments))) or 1.0
    close = [abs(moments[i] - moments[j]) <= _MOMENT_RTOL * scale for i, j in ((0, 1), (1, 2), (0, 2))]
    axes = [vectors[:, k] for k in range(3)]
    if all(close):
        cands = axes + list(np.eye(3)) + list(_fibonacci(240))
    elif any(close):
        pair = [(0, 1), (1, 2), (0, 2)][close.index(True)]
        lone = ({0, 1, 2} - set(pair)).pop()
        u, v = vectors[:, pair[0]], vectors[:, pair[1]]
        plane = [math.cos(t) * u + math.sin(t) * v for t in np.linspace(0, math.pi, 36, endpoint=False)]
        cands = [vectors[:, lone], *axes, *np.eye(3), *plane]
    else:
        cands = axes + list(np.eye(3))
    return _distinct(cands)


def _order_about(tester: _Tester, axis: np.ndarray) -> int:
    """0 when every turn about ``axis`` holds (continuous), else the largest n <= MAX_ORDER whose 2 pi / n turn
    holds, else 1."""
    if all(tester.holds(axis_angle_to_matrix(axis, t)) for t in CONTINUOUS_TEST_ANGLES):
        return 0
    for n in range(MAX_ORDER, 1, -1):
        if tester.holds(axis_angle_to_matrix(axis, 2 * math.pi / n)):
            return n
    return 1


def detect_symmetry(mesh: trimesh.Trimesh, centre: np.ndarray | None = None, relative_tolerance: float = RELATIVE_TOLERANCE,
                    seed: int = 0) -> DetectedSymmetry:
    """The proper-rotation symmetry of the closed ``mesh`` about ``centre`` (default: its centre of mass).

    The main axis is the candidate of highest order (continuous counts highest); flips are searched
    perpendicular to it. When all three principal moments agree and the mesh's coordinate axes are
    symmetry axes (a cube modelled axis-aligned), every coordinate-axis turn that holds is a generator.
    """
    c = np.asarray(mesh.center_mass if centre is None else centre, float)
    diag = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    tol = max(MIN_TOLERANCE, relative_tolerance * diag)
    tester = _Tester(mesh, c, tol, seed)
    props = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    inertia = props.moment_inertia
    moments, vectors = np.linalg.eigh(inertia)
    best_axis, best_order = None, 1
    found: list[tuple[np.ndarray, int]] = []
    for axis in _candidate_axes(moments, vectors):
        n = _order_about(tester, axis)
        if n != 1:
            found.append((axis, n))
        rank = math.inf if n == 0 else n
        if n != 1 and rank > (math.inf if best_order == 0 else best_order):
            best_axis, best_order = axis, n
        if n == 0:
            break  # a continuous axis: the flips are all that is left to find
    if best_axis is None:
        return DetectedSymmetry(centre=c, tolerance=tol)
    best_axis = _canonical_sign(best_axis)
    # polyhedral groups: only about the coordinate axes, where products of the generators close exactly
    if best_order != 0 and all(abs(moments[i] - moments[j]) <= _MOMENT_RTOL * float(np.max(np.abs(moments)))
                               for i, j in ((0, 1), (1, 2))):
        coord = [(e, n) for e, n in found if np.isclose(np.abs(e).max(), 1.0, atol=1e-9)]
        if len(coord) >= 2:
            gens = [axis_angle_to_matrix(np.round(e), 2 * math.pi / n) for e, n in coord]
            try:
                group = _close_group(gens)
                return DetectedSymmetry(centre=c, axis=best_axis, order=best_order, rotations=group, tolerance=tol)
            except ValueError:
                pass
    flips = _flips(tester, best_axis, best_order)
    gens = [axis_angle_to_matrix(f, math.pi) for f in flips]
    if best_order >= 2:
        gens.append(axis_angle_to_matrix(best_axis, 2 * math.pi / best_order))
    try:
        group = _close_group(gens)
    except ValueError:  # approximate axes that do not close: keep the main axis alone
        flips, group = (), _close_group(gens[-1:] if best_order >= 2 else [])
    return DetectedSymmetry(centre=c, axis=best_axis, order=best_order, flips=tuple(flips), rotations=group, tolerance=tol)


def _canonical_sign(a: np.ndarray) -> np.ndarray:
    """``a`` or ``-a`` (the same axis of symmetry), whichever has its largest component positive."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    return a if a[np.argmax(np.abs(a))] > 0 else -a


def _flips(tester: _Tester, axis: np.ndarray, order: int) -> list[np.ndarray]:
    """Unit axes perpendicular to ``axis`` about which a half turn holds: one suffices with a continuous axis
    (the turns carry it to every other); an n-fold axis has n of them if any, one in each of n directions."""
    u, v = perpendicular_basis(axis)
    if order == 0:
        return [_canonical_sign(u)] if tester.holds(axis_angle_to_matrix(u, math.pi)) else []
    n = max(order, 1)
    # flip axes of a dihedral group lie every pi/n; search a fine fan for the first, the rest follow from it
    for t in np.linspace(0, math.pi / n, 19, endpoint=False):
        f = math.cos(t) * u + math.sin(t) * v
        if tester.holds(axis_angle_to_matrix(f, math.pi)):
            return [_canonical_sign(f)]
    return []


def symmetry_about(detected: DetectedSymmetry, origin: np.ndarray, R_to_from: np.ndarray | None = None,
                   tolerance: float | None = None) -> tuple[Symmetry, list[str]]:
    """The project's :class:`Symmetry` (rotations about ``origin``) of a detected group, expressed in a frame turned
    by ``R_to_from`` (default identity), and notes on the elements left out because they move ``origin`` (a rotation
    about the centre is a rotation about ``origin`` only when it fixes ``origin``)."""
    R = np.eye(3) if R_to_from is None else np.asarray(R_to_from, float)
    tol = detected.tolerance if tolerance is None else tolerance
    arm = np.asarray(detected.centre, float) - np.asarray(origin, float)  # from the origin to the centre, mesh frame
    notes: list[str] = []
    axis = None
    if detected.continuous:
        off = arm - (arm @ detected.axis) * detected.axis
        if np.linalg.norm(off) <= tol:
            axis = R @ detected.axis
        else:
            notes.append(f"the continuous symmetry axis passes {np.linalg.norm(off) * 1000:.1f} mm from the canonical origin: "
                         "left out (a symmetry must turn about the origin)")
    kept = [S for S in detected.rotations if np.linalg.norm(S @ arm - arm) <= tol]
    if len(kept) < len(detected.rotations):
        notes.append(f"{len(detected.rotations) - len(kept)} of the {len(detected.rotations)} discrete symmetries move the "
                     "canonical origin: left out")
    group = _close_group([R @ S @ R.T for S in kept if not np.allclose(S, np.eye(3))]) if len(kept) > 1 else (np.eye(3),)
    return Symmetry(continuous_axis=None if axis is None else axis / np.linalg.norm(axis), discrete=group), notes


def same_symmetry(a: Symmetry, b: Symmetry, angle_tol: float = math.radians(2.0)) -> bool:
    """True when two groups are the same: the same continuous axis (either sign) or none, and the same discrete
    rotations (as sets, each within ``angle_tol`` [rad])."""
    if (a.continuous_axis is None) != (b.continuous_axis is None):
        return False
    if a.continuous_axis is not None and abs(float(np.dot(a.continuous_axis, b.continuous_axis))) < math.cos(angle_tol):
        return False

    def reduce(sym: Symmetry) -> list[np.ndarray]:
        # with a continuous axis, turns about it are already in the group: compare what the discrete part adds
        if sym.continuous_axis is None:
            return list(sym.discrete)
        ax = np.asarray(sym.continuous_axis, float)
        return [S for S in sym.discrete if abs(float((S @ ax) @ ax)) < 0.99 or float((S @ ax) @ ax) < 0]

    ra, rb = reduce(a), reduce(b)
    if a.continuous_axis is None:
        from ..geometry import rotation_angle

        match = lambda X, ys: any(rotation_angle(X.T @ Y) <= angle_tol for Y in ys)  # noqa: E731
        return len(ra) == len(rb) and all(match(X, rb) for X in ra) and all(match(Y, ra) for Y in rb)
    ax = np.asarray(a.continuous_axis, float)
    flips_a = any(float((S @ ax) @ ax) < 0 for S in a.discrete)
    flips_b = any(float((S @ ax) @ ax) < 0 for S in b.discrete)
    return flips_a == flips_b


def given_symmetry(mesh: trimesh.Trimesh, generators: Sequence[tuple[np.ndarray, int]], what: str,
                   relative_tolerance: float = 2 * RELATIVE_TOLERANCE, seed: int = 0) -> DetectedSymmetry:
    """A symmetry given in pair.toml (generators: unit axis through the centre of mass, order 0 = continuous or n),
    checked against the mesh: ConfigError names a generator the mesh does not have (or a group that is not one)."""
    from ..errors import ConfigError

    c = np.asarray(mesh.center_mass, float)
    if not generators:
        return DetectedSymmetry(centre=c)
    diag = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    tester = _Tester(mesh, c, max(MIN_TOLERANCE, relative_tolerance * diag), seed)
    for axis, order in generators:
        angles = CONTINUOUS_TEST_ANGLES if order == 0 else (2 * math.pi / order,)
        if not all(tester.holds(axis_angle_to_matrix(axis, t)) for t in angles):
            kind = "continuous" if order == 0 else f"{order}-fold"
            raise ConfigError(f"{what}: symmetry {kind} about {np.round(axis, 3).tolist()} (through the centre of mass "
                              f"{np.round(c, 4).tolist()}) does not hold: the turned mesh stands more than "
                              f"{tester.tolerance * 1000:.1f} mm off itself")
    main = next(((a, n) for a, n in generators if n == 0), max(generators, key=lambda g: g[1]))
    axis, order = _canonical_sign(main[0]), main[1]
    others = [(a, n) for a, n in generators if a is not main[0]]
    if order == 0 and any(abs(float(a @ axis)) > 1e-3 or n != 2 for a, n in others):
        raise ConfigError(f"{what}: with a continuous axis, the other symmetry axes must be 2-fold and perpendicular to it")
    flips = tuple(_canonical_sign(a) for a, n in others if n == 2 and abs(float(a @ axis)) < 1e-3)
    gens = [axis_angle_to_matrix(a, 2 * math.pi / n) for a, n in generators if n >= 2]
    try:
        group = _close_group(gens)
    except ValueError:
        raise ConfigError(f"{what}: the given symmetry axes do not form a finite group (more than 64 rotations)") from None
    return DetectedSymmetry(centre=c, axis=axis, order=order, flips=flips, rotations=group, tolerance=tester.tolerance)
