"""Poses, rotations and symmetry groups: the one home of rotation math (numpy).

Conventions (stated once, used everywhere):

* Column vectors. A pose is a float64 4x4 homogeneous matrix named
  ``T_to_from``: ``p_to = T_to_from @ p_from``. ``T_world_obj`` places an
  object's frame in the world.
* Rotations are 3x3 proper orthogonal matrices. Quaternions are ``wxyz``
  (MuJoCo order); SciPy's ``xyzw`` is only touched inside this module.
* Angles in radians, lengths in metres.
* Random rotations are uniform on SO(3) (normalised Gaussian quaternions),
  drawn from a passed-in ``np.random.Generator``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

AXES = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}


# ----------------------------------------------------------------------------- poses
def make_pose(rotation: np.ndarray | None = None, translation: Iterable[float] | None = None) -> np.ndarray:
    """4x4 pose from a 3x3 rotation and a translation [m] (identity where omitted)."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    if translation is not None:
        T[:3, 3] = np.asarray(translation, dtype=float)
    return T


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform, exact (R^T, -R^T t)."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def transform_points(T_to_from: np.ndarray, points_from: np.ndarray) -> np.ndarray:
    """Apply a pose to an (N,3) array of points."""
    return points_from @ T_to_from[:3, :3].T + T_to_from[:3, 3]


# ------------------------------------------------------------------------- rotations
def quat_wxyz_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    q = np.asarray(q_wxyz, dtype=float)
    return Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    return q if q[0] >= 0 else -q


def axis_angle_to_matrix(axis: Iterable[float], angle: float) -> np.ndarray:
    """Rotation by ``angle`` [rad] about ``axis`` (normalised here)."""
    a = np.asarray(axis, dtype=float)
    n = np.linalg.norm(a)
    if n == 0.0:
        return np.eye(3)
    return Rotation.from_rotvec(a / n * angle).as_matrix()


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).as_rotvec()


def rot_x(angle: float) -> np.ndarray:
    return axis_angle_to_matrix(AXES["x"], angle)


def rot_y(angle: float) -> np.ndarray:
    return axis_angle_to_matrix(AXES["y"], angle)


def rot_z(angle: float) -> np.ndarray:
    return axis_angle_to_matrix(AXES["z"], angle)


def rotation_angle(R: np.ndarray) -> float:
    """Geodesic angle [rad] of a rotation, atan2 form (stable near 0 and pi)."""
    skew = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return float(np.arctan2(0.5 * np.linalg.norm(skew), 0.5 * (np.trace(R) - 1.0)))


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniform random rotation on SO(3) (normalised Gaussian quaternion)."""
    q = rng.normal(size=4)
    return quat_wxyz_to_matrix(q / np.linalg.norm(q))


def random_unit_vector(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def matrix_to_euler_xyz(R: np.ndarray) -> np.ndarray:
    """Extrinsic-free 'XYZ' (intrinsic) Euler angles [rad], as the 2BY2 anchors compute them."""
    return Rotation.from_matrix(R).as_euler("XYZ")


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (SVD), for drifted products."""
    U, _, Vt = np.linalg.svd(R)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


# -------------------------------------------------------------------------- symmetry
@dataclass(frozen=True)
class Symmetry:
    """Proper-rotation symmetry group of an object, in its canonical frame.

    ``continuous_axis``: unit axis (canonical frame, through the canonical
    origin) about which every rotation is a symmetry, or None.
    ``discrete``: finite rotations (3x3, identity included) that map the shape
    onto itself; combined with the continuous axis when both are present.

    Built from the 2BY2 JSON annotation (mirror symmetry about x/y/z and
    rotational symmetry about x/y/z) by :meth:`from_annotation`. Mirrors are
    not rigid motions; two mirrors compose to a 180-degree rotation about the
    third axis, which is what a robot can exploit.
    """

    continuous_axis: np.ndarray | None = None
    discrete: tuple[np.ndarray, ...] = field(default_factory=lambda: (np.eye(3),))

    @staticmethod
    def from_annotation(annotation: Mapping[str, object]) -> Symmetry:
        """``{"mirror": ["x", "y"], "rotation": {"z": 0}}``; order 0 = continuous.

        ``mirror``: axes whose perpendicular plane mirrors the shape (mirror
        "x" maps x -> -x). ``rotation``: axis -> order n (n-fold, 2 = 180 deg,
        0 = continuous). At most one continuous axis.
        """
        from .errors import ConfigError

        mirrors = list(annotation.get("mirror", []) or [])
        rotations = dict(annotation.get("rotation", {}) or {})
        bad = [a for a in [*mirrors, *rotations] if a not in AXES]
        if bad:
            raise ConfigError(f"symmetry axis {bad[0]!r} is not one of {sorted(AXES)}")
        unknown = set(annotation) - {"mirror", "rotation"}
        if unknown:
            raise ConfigError(f"symmetry key {sorted(unknown)[0]!r} is not one of ['mirror', 'rotation']")
        continuous = [a for a, n in rotations.items() if int(n) == 0]
        if len(continuous) > 1:
            raise ConfigError(f"at most one continuous symmetry axis, got {continuous}")
        gens: list[np.ndarray] = []
        for a, n in rotations.items():
            n = int(n)
            if n >= 2:
                gens.append(axis_angle_to_matrix(AXES[a], 2 * np.pi / n))
        # Two mirror planes perpendicular to axes a and b compose to a 180-degree
        # rotation about the third axis.
        for i, a in enumerate(mirrors):
            for b in mirrors[i + 1 :]:
                c = ({"x", "y", "z"} - {a, b}).pop()
                gens.append(axis_angle_to_matrix(AXES[c], np.pi))
        axis = AXES[continuous[0]].copy() if continuous else None
        return Symmetry(continuous_axis=axis, discrete=_close_group(gens))

    def elements(self, n_continuous: int = 12) -> list[np.ndarray]:
        """Sampled group elements: ``n_continuous`` steps about the continuous axis times the discrete set."""
        rots = [np.eye(3)]
        if self.continuous_axis is not None:
            rots = [axis_angle_to_matrix(self.continuous_axis, 2 * np.pi * k / n_continuous) for k in range(n_continuous)]
        return [c @ d for c in rots for d in self.discrete]

    def rotation_error(self, R_est: np.ndarray, R_true: np.ndarray) -> float:
        """Smallest geodesic angle [rad] between ``R_est`` and ``R_true @ S`` over symmetries S.

        With a continuous axis a the minimum over rotations about a is
        ``arccos((R_est a) . (R_true a))`` (exact, no sampling), taken over
        the discrete elements too.
        """
        best = np.inf
        for S in self.discrete:
            Rt = R_true @ S
            if self.continuous_axis is not None:
                a = self.continuous_axis
                c = float(np.clip((R_est @ a) @ (Rt @ a), -1.0, 1.0))
                ang = float(np.arccos(c))
            else:
                ang = rotation_angle(Rt.T @ R_est)
            best = min(best, ang)
        return best

    def align(self, R_est: np.ndarray, R_true: np.ndarray) -> np.ndarray:
        """The symmetric equivalent of ``R_true`` closest to ``R_est`` (for Euler metrics)."""
        best, best_R = np.inf, R_true
        for S in self.discrete:
            Rt = R_true @ S
            if self.continuous_axis is not None:
                # rotate about the (body) axis so Rt matches R_est as well as possible
                a = self.continuous_axis
                M = Rt.T @ R_est  # residual in the body frame
                # best angle about a: maximise tr(Rz(th)^T M) -> atan2 of the in-plane part
                u, v = perpendicular_basis(a)
                th = np.arctan2(v @ M @ u - u @ M @ v, u @ M @ u + v @ M @ v)
                Rt = Rt @ axis_angle_to_matrix(a, th)
            ang = rotation_angle(Rt.T @ R_est)
            if ang < best:
                best, best_R = ang, Rt
        return best_R


def perpendicular_basis(a: np.ndarray, helper: np.ndarray | None = None,
                        fallback: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (u, v) with (u, v, a) right-handed, for a unit ``a``; u = a x helper, normalised
    (``fallback`` instead when ``helper`` is within ~25 deg of ``a``). Defaults: x, else y."""
    helper = AXES["x"] if helper is None else np.asarray(helper, float)
    fallback = AXES["y"] if fallback is None else np.asarray(fallback, float)
    if abs(float(np.dot(a, helper))) >= 0.9:
        helper = fallback
    u = np.cross(a, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def _close_group(generators: list[np.ndarray], max_size: int = 64) -> tuple[np.ndarray, ...]:
    """Finite group generated by rotation matrices (identity included)."""
    elems = [np.eye(3)]
    frontier = list(generators)
    while frontier:
        g = frontier.pop()
        if any(np.allclose(g, e, atol=1e-9) for e in elems):
            continue
        elems.append(g)
        if len(elems) > max_size:
            raise ValueError("symmetry group does not close (more than 64 elements)")
        frontier.extend(g @ e for e in list(elems))
        frontier.extend(e @ g for e in list(elems))
    return tuple(elems)


def relative_pose_error(T_world_a: np.ndarray, T_world_b: np.ndarray, symmetry_a: Symmetry,
                        point_a: np.ndarray | None = None) -> tuple[float, float]:
    """Translation [m] and rotation [rad] error of A's pose relative to B against assembled (identity).

    Both poses place the objects' canonical frames; in the canonical
    assembled state ``T_b_a = inv(T_world_b) @ T_world_a`` is the identity.
    The translation error is the displacement of ``point_a`` (A's reference
    point in its canonical frame, e.g. its centre; default the origin), so a
    tilt is not counted again through a lever arm. Rotation error is taken
    modulo A's symmetry; ``point_a`` should lie on A's symmetry axes.
    """
    T_b_a = invert_pose(T_world_b) @ T_world_a
    p = np.zeros(3) if point_a is None else np.asarray(point_a, dtype=float)
    shift = T_b_a[:3, :3] @ p + T_b_a[:3, 3] - p
    return float(np.linalg.norm(shift)), symmetry_a.rotation_error(T_b_a[:3, :3], np.eye(3))
