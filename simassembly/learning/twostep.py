"""The two-step pairwise pose network (2BY2 paper, Method): Branch B, then Branch A given canonical B.

Pose convention (what the network predicts, and in which direction)
--------------------------------------------------------------------
For one object with observed points ``p_obs`` (any frame, e.g. world, [m])
and observed centroid ``c = mean(p_obs)``, a :class:`PoseOutput` holds

* ``R_obs_canon [B, 3, 3]``: the rotation placing the canonical frame in the
  observed frame (``R(Qx) = Q R(x)`` for a rotation Q of the input);
* ``offset [B, 3]`` [m]: the canonical origin minus the centroid, in the
  observed frame (rotates with the input; unlike a canonical-frame
  translation it does not depend on the object's symmetry).

From them, the transform taking observed points to canonical::

    p_canon = R_canon_obs @ (p_obs - c) + t_canon,
    R_canon_obs = R_obs_canon^T,  t_canon = -R_canon_obs @ offset,

and as a 4x4 ``M_X = T_canonical_observed`` (DESIGN §3) by
:meth:`PoseOutput.to_matrix` / :func:`pose_to_matrix`. Training targets
come from ``M_X`` and the centroid by :func:`targets_from_matrix`.

Branch B sees B's cloud. Branch A sees A's cloud and B's cloud in B's
canonical frame (ground truth in training, predicted at test:
:func:`canonicalize`); B's SO(3)-invariant feature gives one scalar per
vector channel of A's per-point equivariant feature (:func:`fuse_channels`),
which keeps equivariance in A's input. Rotation head: VN layers down to two
vectors, Gram-Schmidt. Translation head: the same down to one vector (the
offset). The heads mix vector channels with coefficients from invariant
features, so they stay exactly equivariant.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import nn

from .encoders import EncoderOutput, make_encoder
from .rotations import SymmetryBatch, gram_schmidt, symmetric_geodesic
from .vn import VNLinear, VNLinearLeakyReLU


# --------------------------------------------------------------------- config
@dataclass(frozen=True)
class TwoStepConfig:
    """Sizes of the two-step network (CPU-sized defaults).

    ``k``: kNN sizes, one encoder branch each (``(8, 16)`` two-scale, ``(16,)`` single-scale).
    ``dynamic_graph``: later edge-conv layers on a kNN graph in feature space (DGCNN) or,
    if False, on the coordinate graph (cheaper). ``channels``: vector channels per edge-conv
    layer; ``feat_channels``: encoder output vector channels. ``context_k`` /
    ``context_channels``: Branch A's encoder of canonical B (only its invariant feature is
    used, so it is smaller: single-scale by default). ``input_scale``: clouds are multiplied by it
    inside the network (objects of ~0.1 m become ~1); outputs are in the caller's units.
    Loss: ``lambda_rot`` per rad of geodesic error + ``lambda_trans`` per unit (m) of mean L1.
    """

    n_points: int = 512
    k: tuple[int, ...] = (8, 16)
    dynamic_graph: bool = True
    channels: int = 16
    n_layers: int = 3
    feat_channels: int = 32
    context_k: tuple[int, ...] = (8,)
    context_channels: int = 16
    head_hidden: int = 64
    encoder: str = "vn_dgcnn"
    input_scale: float = 10.0
    lambda_rot: float = 1.0
    lambda_trans: float = 10.0

    @staticmethod
    def tiny() -> TwoStepConfig:
        """For tests: a few thousand parameters, N = 64."""
        return TwoStepConfig(n_points=64, k=(4, 8), channels=6, n_layers=2, feat_channels=8,
                             context_k=(4,), context_channels=6, head_hidden=16)

    def single_scale(self, k: int = 16) -> TwoStepConfig:
        return replace(self, k=(k,))


# ------------------------------------------------------------------ pose I/O
@dataclass
class PoseOutput:
    """One object's predicted pose (see the module docstring for the convention)."""

    R_obs_canon: torch.Tensor  # [B, 3, 3]
    offset: torch.Tensor  # [B, 3], observed frame [m]
    centroid: torch.Tensor  # [B, 3], observed frame [m]

    @property
    def R_canon_obs(self) -> torch.Tensor:
        return self.R_obs_canon.transpose(-1, -2)

    @property
    def t_canon(self) -> torch.Tensor:
        """Canonical coordinates of the observed centroid [m]."""
        return -(self.R_canon_obs @ self.offset[..., None]).squeeze(-1)

    def to_matrix(self) -> np.ndarray:
        """``M_X = T_canonical_observed`` as float64 numpy ``[B, 4, 4]``."""
        return pose_to_matrix(self.R_canon_obs.detach().cpu().double().numpy(),
                              self.t_canon.detach().cpu().double().numpy(),
                              self.centroid.detach().cpu().double().numpy())


def pose_to_matrix(R_canon_obs: np.ndarray, t_canon: np.ndarray, centroid: np.ndarray) -> np.ndarray:
    """4x4 ``T_canonical_observed`` from ``p_canon = R (p - c) + t``; batched over leading axes."""
    R, t, c = np.asarray(R_canon_obs, float), np.asarray(t_canon, float), np.asarray(centroid, float)
    M = np.zeros((*R.shape[:-2], 4, 4))
    M[..., :3, :3] = R
    M[..., :3, 3] = t - np.einsum("...ij,...j->...i", R, c)
    M[..., 3, 3] = 1.0
    return M


def targets_from_matrix(M_X: np.ndarray, centroid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Training targets ``(R_obs_canon [.., 3, 3], offset [.., 3] [m])`` from ``M_X = T_canonical_observed``
    and the observed centroid (both batched over leading axes or single)."""
    M, c = np.asarray(M_X, float), np.asarray(centroid, float)
    R_oc = np.swapaxes(M[..., :3, :3], -1, -2)
    origin_obs = -np.einsum("...ij,...j->...i", R_oc, M[..., :3, 3])  # canonical origin in the observed frame
    return R_oc, origin_obs - c


def canonicalize(points_obs: torch.Tensor, pose: PoseOutput) -> torch.Tensor:
    """Observed points ``[B, N, 3]`` -> canonical frame by ``pose`` (for Branch A's B input at test)."""
    centred = points_obs - pose.centroid[:, None]
    return centred @ pose.R_obs_canon + pose.t_canon[:, None]  # (R_co (p - c))^T = (p - c)^T R_oc


# --------------------------------------------------------------------- heads
def fuse_channels(equivariant: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """Scale each vector channel by one invariant scalar: ``[B, N, 3, C] * [B, C] -> [B, N, 3, C]``.

    Equivariant in the vectors (``(R x) s = R (x s)``). The released 2BY2 code
    scales the x, y and z components by different scalars, which is not.
    """
    return equivariant * scale[:, None, None, :]


class EquivariantHead(nn.Module):
    """Global VN feature ``[B, 3, C]`` (+ invariant ``[B, D]``) -> ``n_out`` vectors ``[B, 3, n_out]``.

    One VN layer, then ``out = h @ (W + A(inv))``: fixed channel weights plus
    coefficients from an MLP on the invariants (zero at init). Coefficients
    are invariant, so the output is exactly equivariant.
    """

    def __init__(self, c_in: int, d_inv: int, n_out: int, hidden: int) -> None:
        super().__init__()
        self.vn = VNLinearLeakyReLU(c_in, c_in)
        self.out = VNLinear(c_in, n_out)
        self.coeff = nn.Sequential(nn.LayerNorm(d_inv), nn.Linear(d_inv, hidden), nn.ReLU(),
                                   nn.Linear(hidden, c_in * n_out))
        nn.init.zeros_(self.coeff[-1].weight)
        nn.init.zeros_(self.coeff[-1].bias)
        self.c_in, self.n_out = c_in, n_out

    def forward(self, g: torch.Tensor, inv: torch.Tensor) -> torch.Tensor:
        h = self.vn(g)
        A = self.coeff(inv).reshape(-1, self.c_in, self.n_out)
        return self.out(h) + h @ A


class PoseHeads(nn.Module):
    """Separate rotation (2 vectors -> Gram-Schmidt) and translation (1 vector) heads."""

    def __init__(self, c_in: int, d_inv: int, hidden: int) -> None:
        super().__init__()
        self.rot = EquivariantHead(c_in, d_inv, 2, hidden)
        self.trans = EquivariantHead(c_in, d_inv, 1, hidden)

    def forward(self, g: torch.Tensor, inv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        v = self.rot(g, inv)
        R = gram_schmidt(v[..., 0], v[..., 1])
        return R, self.trans(g, inv)[..., 0]


def _centre(points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    c = points.mean(dim=1)
    return points - c[:, None], c


# ------------------------------------------------------------------ branches
class BranchB(nn.Module):
    """Pose of B from B's cloud. ``forward(points_b [B, N, 3]) -> PoseOutput`` (any position: centred inside)."""

    def __init__(self, cfg: TwoStepConfig = TwoStepConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = make_encoder(cfg.encoder, cfg.k, cfg.channels, cfg.n_layers, cfg.feat_channels,
                                    cfg.dynamic_graph)
        self.heads = PoseHeads(self.encoder.c_out, self.encoder.d_inv, cfg.head_hidden)

    def forward(self, points_b: torch.Tensor) -> PoseOutput:
        x, c = _centre(points_b)
        enc: EncoderOutput = self.encoder(x * self.cfg.input_scale)
        R, off = self.heads(enc.global_, enc.invariant)
        return PoseOutput(R, off / self.cfg.input_scale, c)


class BranchA(nn.Module):
    """Pose of A from A's cloud and B's cloud in B's canonical frame.

    ``forward(points_a [B, N, 3], points_b_canon [B, M, 3]) -> PoseOutput`` for A.
    A is centred inside; ``points_b_canon`` is used as given (canonical frame, [m]).
    A's pose is relative to the assembled canonical frame, i.e. B's.
    """

    def __init__(self, cfg: TwoStepConfig = TwoStepConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = make_encoder(cfg.encoder, cfg.k, cfg.channels, cfg.n_layers, cfg.feat_channels,
                                    cfg.dynamic_graph)
        self.context = make_encoder(cfg.encoder, cfg.context_k, cfg.context_channels, cfg.n_layers,
                                    cfg.context_channels, cfg.dynamic_graph)
        c, d_ctx = self.encoder.c_out, self.context.d_inv
        # one invariant scalar per vector channel of A, in (0, 2), 1 at init
        self.to_scale = nn.Sequential(nn.LayerNorm(d_ctx), nn.Linear(d_ctx, cfg.head_hidden), nn.ReLU(),
                                      nn.Linear(cfg.head_hidden, c))
        nn.init.zeros_(self.to_scale[-1].weight)
        nn.init.zeros_(self.to_scale[-1].bias)
        self.post = VNLinearLeakyReLU(c, c)
        self.heads = PoseHeads(c, self.encoder.d_inv + d_ctx, cfg.head_hidden)

    def forward(self, points_a: torch.Tensor, points_b_canon: torch.Tensor) -> PoseOutput:
        s = self.cfg.input_scale
        x, c = _centre(points_a)
        enc_a: EncoderOutput = self.encoder(x * s)
        enc_b: EncoderOutput = self.context(points_b_canon * s)
        scale = 2.0 * torch.sigmoid(self.to_scale(enc_b.invariant))  # [B, C]
        g = self.post(fuse_channels(enc_a.points, scale)).mean(dim=1)  # [B, 3, C]
        R, off = self.heads(g, torch.cat([enc_a.invariant, enc_b.invariant], dim=-1))
        return PoseOutput(R, off / s, c)


class TwoStepNet(nn.Module):
    """Both branches. Train them separately (``net.branch_b``, ``net.branch_a`` with ground-truth
    canonical B); :meth:`forward` chains them with the predicted B pose, as at test."""

    def __init__(self, cfg: TwoStepConfig = TwoStepConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.branch_b = BranchB(cfg)
        self.branch_a = BranchA(cfg)

    def forward(self, points_a: torch.Tensor, points_b: torch.Tensor) -> tuple[PoseOutput, PoseOutput]:
        """Observed clouds ``[B, N, 3]`` each -> ``(pose_a, pose_b)``; A's pose uses B canonicalised by pose_b."""
        pose_b = self.branch_b(points_b)
        pose_a = self.branch_a(points_a, canonicalize(points_b, pose_b).detach())
        return pose_a, pose_b

    @torch.no_grad()
    def predict(self, points_a: torch.Tensor, points_b: torch.Tensor) -> tuple[PoseOutput, PoseOutput]:
        """As :meth:`forward` without gradients (call ``model.eval()`` first, by the project's rule)."""
        return self.forward(points_a, points_b)


# ----------------------------------------------------------------------- loss
@dataclass
class LossTerms:
    total: torch.Tensor  # scalar
    rot: torch.Tensor  # mean symmetric geodesic error [rad]
    trans: torch.Tensor  # mean L1 over xyz of the offset [m]


def pose_loss(
    pred: PoseOutput,
    R_obs_canon_gt: torch.Tensor,
    offset_gt: torch.Tensor,
    symmetry: object = None,
    lambda_rot: float = 1.0,
    lambda_trans: float = 10.0,
) -> LossTerms:
    """``lambda_trans * L1(offset) + lambda_rot * geodesic(R)``, the geodesic minimised over symmetry.

    ``symmetry``: a :class:`SymmetryBatch`, one ``geometry.Symmetry`` for the whole
    batch, a list of them (one per sample, None entries allowed), or None.
    The offset is symmetry-free (the axes pass through the canonical origin).
    """
    B = R_obs_canon_gt.shape[0]
    if symmetry is not None and not isinstance(symmetry, SymmetryBatch):
        symmetry = SymmetryBatch.from_symmetries(symmetry, B, dtype=R_obs_canon_gt.dtype,
                                                 device=R_obs_canon_gt.device)
    rot = symmetric_geodesic(pred.R_obs_canon, R_obs_canon_gt, symmetry).mean()
    trans = (pred.offset - offset_gt).abs().mean()
    return LossTerms(total=lambda_rot * rot + lambda_trans * trans, rot=rot, trans=trans)
