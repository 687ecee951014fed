"""Rotation math in torch: the twin of :mod:`simassembly.geometry` (numpy).

Conventions (the same as geometry.py, stated once):

* Column vectors; a rotation ``R`` acts as ``p' = R @ p``. Batched tensors
  carry any leading batch shape: rotations ``[..., 3, 3]``, vectors
  ``[..., 3]``, quaternions ``[..., 4]``.
* Quaternions are ``wxyz`` (MuJoCo order), unit norm; :func:`matrix_to_quat_wxyz`
  returns the representative with ``w >= 0``.
* Angles in radians.
* Random rotations are uniform on SO(3) (normalised Gaussian quaternions)
  drawn from a passed-in ``torch.Generator``.
* Symmetry: a rotation ``R`` places an object's canonical frame
  (``p_frame = R @ p_canonical``); a symmetry ``S`` of the shape (canonical
  frame) makes ``R`` and ``R @ S`` the same placement, exactly as
  :meth:`simassembly.geometry.Symmetry.rotation_error`.

Angles use the atan2 form so that their gradient stays finite at 0 and at pi;
norms use ``sqrt(sum(x*x) + eps)`` for the same reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

_EPS = 1e-12  # inside sqrt: keeps gradients finite at zero-length vectors


def _norm(v: torch.Tensor, dim: int = -1, keepdim: bool = False, eps: float = _EPS) -> torch.Tensor:
    return ((v * v).sum(dim=dim, keepdim=keepdim) + eps).sqrt()


# ------------------------------------------------------------------ quaternions
def quat_wxyz_to_matrix(q_wxyz: torch.Tensor) -> torch.Tensor:
    """``[..., 4]`` quaternion (any nonzero norm) -> ``[..., 3, 3]`` rotation."""
    w, x, y, z = q_wxyz.unbind(-1)
    s = 2.0 / (q_wxyz * q_wxyz).sum(-1)  # 2/|q|^2 instead of normalising first: orthogonal to rounding
    R = torch.stack(
        [
            1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y),
            s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x),
            s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y),
        ],
        dim=-1,
    )
    return R.reshape(*q_wxyz.shape[:-1], 3, 3)


def matrix_to_quat_wxyz(R: torch.Tensor) -> torch.Tensor:
    """``[..., 3, 3]`` rotation -> unit quaternion ``[..., 4]`` with ``w >= 0``.

    Takes, per sample, the best-conditioned of the four candidate formulas
    (the one with the largest ``|component|``), so it is exact near 180 deg.
    """
    m = R
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # 4*c^2 for c = w, x, y, z
    sq = torch.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    r = (sq.clamp_min(0.0) + _EPS).sqrt()  # 2|c|
    d21, d02, d10 = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    s01, s02, s12 = m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1]
    # candidate c: row k is 4*c_k*(w, x, y, z), divided by 2*(2|c_k|)
    cands = torch.stack(
        [
            torch.stack([r[..., 0] ** 2, d21, d02, d10], -1) / (2 * r[..., 0:1]),
            torch.stack([d21, r[..., 1] ** 2, s01, s02], -1) / (2 * r[..., 1:2]),
            torch.stack([d02, s01, r[..., 2] ** 2, s12], -1) / (2 * r[..., 2:3]),
            torch.stack([d10, s02, s12, r[..., 3] ** 2], -1) / (2 * r[..., 3:4]),
        ],
        dim=-2,
    )  # [..., 4, 4]
    best = sq.argmax(dim=-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    q = q / _norm(q, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


# ------------------------------------------------------------------- rotations
def axis_angle_to_matrix(axis: torch.Tensor, angle: torch.Tensor | float) -> torch.Tensor:
    """Rotation by ``angle`` [rad] about ``axis`` ``[..., 3]`` (normalised here); Rodrigues."""
    a = axis / _norm(axis, keepdim=True)
    angle = torch.as_tensor(angle, dtype=a.dtype, device=a.device)
    half = 0.5 * angle
    q = torch.cat([torch.cos(half)[..., None], torch.sin(half)[..., None] * a], dim=-1)
    return quat_wxyz_to_matrix(q)


def rot_z(angle: torch.Tensor | float, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Rotation by ``angle`` [rad] about +z."""
    angle = torch.as_tensor(angle, dtype=dtype)
    return axis_angle_to_matrix(torch.tensor([0.0, 0.0, 1.0], dtype=dtype).expand(*angle.shape, 3), angle)


def rotation_angle(R: torch.Tensor) -> torch.Tensor:
    """Geodesic angle [rad] of ``[..., 3, 3]`` rotations: ``atan2(|skew|/2, (tr-1)/2)``.

    Unlike ``acos((tr-1)/2)`` its gradient is finite at 0 and at pi (eps
    inside the norm). At exactly 0 it returns ~1e-6 rad, not 0.
    """
    skew = torch.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    return torch.atan2(0.5 * _norm(skew), 0.5 * (tr - 1.0))


def geodesic_angle(R_a: torch.Tensor, R_b: torch.Tensor) -> torch.Tensor:
    """Angle [rad] of ``R_a^T R_b`` (the geodesic distance on SO(3))."""
    return rotation_angle(R_a.transpose(-1, -2) @ R_b)


def vector_angle(u: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Angle [rad] between vectors ``[..., 3]``: ``atan2(|u x w|, u . w)``, stable at 0 and pi."""
    return torch.atan2(_norm(torch.linalg.cross(u, w)), (u * w).sum(-1))


def random_rotation(
    batch_shape: int | Sequence[int] = (),
    *,
    generator: torch.Generator | None = None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Uniform random rotations ``[*batch_shape, 3, 3]`` (normalised Gaussian quaternions)."""
    shape = (batch_shape,) if isinstance(batch_shape, int) else tuple(batch_shape)
    q = torch.randn(*shape, 4, generator=generator, dtype=dtype, device=device)
    return quat_wxyz_to_matrix(q)


def gram_schmidt(v1: torch.Tensor, v2: torch.Tensor, eps: float = _EPS) -> torch.Tensor:
    """Rotation ``[..., 3, 3]`` whose columns are ``v1`` normalised, ``v2``'s part orthogonal
    to it normalised, and their cross product (the 6D representation).

    Equivariant: ``gram_schmidt(Q v1, Q v2) = Q gram_schmidt(v1, v2)`` for any rotation Q.
    """
    e1 = v1 / _norm(v1, keepdim=True, eps=eps)
    u2 = v2 - (e1 * v2).sum(-1, keepdim=True) * e1
    e2 = u2 / _norm(u2, keepdim=True, eps=eps)
    e3 = torch.linalg.cross(e1, e2)
    return torch.stack([e1, e2, e3], dim=-1)


# -------------------------------------------------------------------- symmetry
@dataclass(frozen=True)
class SymmetryBatch:
    """Per-sample symmetry groups, packed for batched losses.

    ``axis``: ``[B, 3]`` unit continuous axis (canonical frame), zeros where none;
    ``has_axis``: ``[B]`` bool; ``discrete``: ``[B, K, 3, 3]`` discrete elements,
    groups smaller than K padded by repeating the identity (a repeated
    element does not change a minimum).
    """

    axis: torch.Tensor
    has_axis: torch.Tensor
    discrete: torch.Tensor

    @staticmethod
    def from_symmetries(
        symmetries: object,
        batch_size: int | None = None,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
    ) -> SymmetryBatch:
        """From one :class:`simassembly.geometry.Symmetry` (repeated ``batch_size`` times),
        a list of them (one per sample), or None (no symmetry)."""
        if symmetries is None or not isinstance(symmetries, (list, tuple)):
            if batch_size is None:
                raise ValueError("batch_size is needed with a single symmetry")
            symmetries = [symmetries] * batch_size
        groups = [tuple(np.eye(3)[None]) if s is None else s.discrete for s in symmetries]
        K = max(len(g) for g in groups)
        disc = np.stack([np.stack(list(g) + [np.eye(3)] * (K - len(g))) for g in groups])
        axes = np.stack([
            np.zeros(3) if s is None or s.continuous_axis is None else np.asarray(s.continuous_axis, float)
            for s in symmetries
        ])
        has = np.array([s is not None and s.continuous_axis is not None for s in symmetries])
        t = lambda a: torch.as_tensor(a, dtype=dtype, device=device)  # noqa: E731
        return SymmetryBatch(axis=t(axes), has_axis=torch.as_tensor(has, device=device), discrete=t(disc))

    def to(self, dtype: torch.dtype) -> SymmetryBatch:
        return SymmetryBatch(self.axis.to(dtype), self.has_axis, self.discrete.to(dtype))


def symmetric_geodesic(R_est: torch.Tensor, R_true: torch.Tensor, sym: SymmetryBatch | None) -> torch.Tensor:
    """Smallest angle [rad] between ``R_est`` and ``R_true @ S`` over the symmetries S, ``[B]``.

    Continuous axis a: the minimum over rotations about a is the angle between
    ``R_est a`` and ``R_true S a`` (exact); discrete elements: the minimum over
    them. ``R_est``, ``R_true``: ``[B, 3, 3]`` placements of the canonical frame.
    """
    if sym is None:
        return geodesic_angle(R_true, R_est)
    sym = sym.to(R_est.dtype)
    Rt = R_true[:, None] @ sym.discrete  # [B, K, 3, 3]
    full = geodesic_angle(Rt, R_est[:, None].expand_as(Rt))  # [B, K]
    a = sym.axis[:, None, :, None]  # [B, 1, 3, 1]
    along = vector_angle((R_est[:, None] @ a).squeeze(-1), (Rt @ a).squeeze(-1))  # [B, K]
    ang = torch.where(sym.has_axis[:, None], along, full)
    return ang.min(dim=1).values
