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

and as a 4x4 ``M_X = T_canonical_observed`` (docs/design.md, "Pose algebra") by
:meth:`PoseOutput.to_matrix` / :func:`pose_to_matrix`. Training targets
come from ``M_X`` and the centroid by :func:`targets_from_matrix`.

Branch B sees B's cloud. Branch A sees A's cloud and B's cloud in B's
canonical frame (ground truth in training, predicted at test:
:func:`canonicalize`); B's SO(3)-invariant feature gives one scalar per
vector channel of A's per-point equivariant feature (:func:`fuse_channels`),
which keeps equivariance in A's input. Rotation head: VN layers down to two
vectors, Gram-Schmidt. Translation head: the same down to one vector (the
offset). The heads mix vector channels with coefficients from invariant
features, so they stay exactly equivariant. The rotation head puts the first
vector on the object's symmetry axis and takes the second axis from a
per-point second moment (:func:`symmetric_frame`): pooled vectors of a
symmetric shape all lie on its axis, so plain Gram-Schmidt cannot learn it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import nn

from .encoders import EncoderOutput, make_encoder
from .rotations import SymmetryBatch, symmetric_geodesic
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
    # Branch A's translation: "equivariant" (an offset vector from the VN head) or "canonical" (A's centroid
    # in canonical coordinates from an MLP on A's invariants and a plain encoding of canonical B, rotated
    # into the observed frame by A's predicted rotation: where A goes is a fact of B's canonical geometry)
    a_translation: str = "equivariant"
    # ablation "w/o two-step" (paper, Ablation): one encoder shared by both objects and Branch A given B's
    # *observed* cloud (centred), so both poses come from the inputs jointly, with no canonical-B step
    joint: bool = False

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


@dataclass
class AxisInfo:
    """Per-sample symmetry layout the rotation head needs (category-level, not ground truth).

    ``primary [B]`` (long): which canonical axis (0 x, 1 y, 2 z) is the object's symmetry axis
    (its continuous axis, or the axis of its discrete rotations; z when it has none);
    ``continuous [B]`` (bool): the object is symmetric under every rotation about it;
    ``discrete [B]`` (bool): it has (only) discrete rotations about it (e.g. 180 degrees).
    """

    primary: torch.Tensor
    continuous: torch.Tensor
    discrete: torch.Tensor

    @staticmethod
    def default(batch: int) -> AxisInfo:
        no = torch.zeros(batch, dtype=torch.bool)
        return AxisInfo(torch.full((batch,), 2, dtype=torch.long), no, no.clone())

    @staticmethod
    def batch(layouts: list[tuple[int, bool, bool]]) -> AxisInfo:
        p, c, d = zip(*layouts, strict=True)
        return AxisInfo(torch.tensor(p, dtype=torch.long), torch.tensor(c, dtype=torch.bool), torch.tensor(d, dtype=torch.bool))

    @staticmethod
    def from_symmetry(sym) -> tuple[int, bool, bool]:
        """(primary axis index, continuous, discrete) of a ``geometry.Symmetry``."""
        if sym.continuous_axis is not None:
            return int(np.argmax(np.abs(sym.continuous_axis))), True, False
        for S in sym.discrete:
            ang = np.arccos(np.clip((np.trace(S) - 1) / 2, -1, 1))
            if ang > 1e-3:  # the rotation axis: the eigenvector of S for eigenvalue 1
                w, V = np.linalg.eig(S)
                axis = np.real(V[:, np.argmin(np.abs(w - 1))])
                return int(np.argmax(np.abs(axis))), False, True
        return 2, False, False


def symmetric_frame(v1: torch.Tensor, v2: torch.Tensor, u: torch.Tensor, info: AxisInfo, eps: float = 1e-20) -> torch.Tensor:
    """Rotation ``[B, 3, 3]`` whose ``primary`` column is ``v1`` and whose next column comes from ``u``'s second moment.

    For a shape symmetric about an axis every pooled equivariant *vector* lies on that axis (a
    symmetry S fixes it), so a second axis from pooled vectors (plain Gram-Schmidt) is noise.
    The second moment ``mean_n u_n u_n^T`` of per-point vectors ``u [B, N, 3]`` is not so limited:
    its top eigenvector in the plane normal to ``v1`` gives the second axis up to sign, which is
    all a 180-degree symmetry leaves to predict; ``v2`` fixes the sign where it can. This eigen
    step is used for discrete symmetry only. Continuous symmetry (the second axis does not matter;
    the eigen gradient is undefined for its equal in-plane eigenvalues) and no symmetry (``v2``
    is informative) use ``v2``'s part orthogonal to ``v1``. Equivariant up to the sign that the
    symmetry makes irrelevant.
    """
    B = v1.shape[0]
    a = v1 / (v1 * v1).sum(-1, keepdim=True).add(eps).sqrt()
    P = torch.eye(3, dtype=v1.dtype).expand(B, 3, 3) - a[:, :, None] * a[:, None, :]
    M = torch.einsum("bni,bnj->bij", u, u) / u.shape[1]
    Mp = P @ M @ P
    # placeholder for continuous samples: distinct eigenvalues, no gradient, result unused
    safe = torch.diag(torch.tensor([1.0, 2.0, 3.0], dtype=v1.dtype)).expand(B, 3, 3)
    Mp = torch.where(info.discrete[:, None, None], Mp, safe)
    _, V = torch.linalg.eigh(Mp)
    e = V[..., -1]
    sign = torch.sign((e * v2).sum(-1, keepdim=True).detach())
    e = e * torch.where(sign == 0, torch.ones_like(sign), sign)
    u2 = (P @ v2[..., None])[..., 0]
    e_gs = u2 / (u2 * u2).sum(-1, keepdim=True).add(eps).sqrt()
    e = torch.where(info.discrete[:, None], e, e_gs)
    third = torch.linalg.cross(a, e)
    # columns (primary p, next q = p+1, last r = p+2) cyclic, so col_r = col_p x col_q keeps det +1
    cols = torch.zeros(B, 3, 3, dtype=v1.dtype)
    p = info.primary
    idx = torch.arange(B)
    cols[idx, :, p] = a
    cols[idx, :, (p + 1) % 3] = e
    cols[idx, :, (p + 2) % 3] = third
    return cols


class PoseHeads(nn.Module):
    """Separate rotation (two vectors + a per-point second moment -> frame) and translation (1 vector) heads."""

    def __init__(self, c_in: int, d_inv: int, hidden: int, c_points: int | None = None) -> None:
        super().__init__()
        self.rot = EquivariantHead(c_in, d_inv, 2, hidden)
        self.trans = EquivariantHead(c_in, d_inv, 1, hidden)
        self.point_vec = VNLinear(c_points or c_in, 1)

    def forward(self, g: torch.Tensor, inv: torch.Tensor, points: torch.Tensor,
                info: AxisInfo | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``g [B,3,C]``, ``inv [B,D]``, per-point features ``points [B,N,3,C']`` -> (R_obs_canon, offset)."""
        v = self.rot(g, inv)
        u = self.point_vec(points)[..., 0]  # [B, N, 3]
        info = info or AxisInfo.default(g.shape[0])
        R = symmetric_frame(v[..., 0], v[..., 1], u, info)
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

    def forward(self, points_b: torch.Tensor, info: AxisInfo | None = None) -> PoseOutput:
        x, c = _centre(points_b)
        enc: EncoderOutput = self.encoder(x * self.cfg.input_scale)
        R, off = self.heads(enc.global_, enc.invariant, enc.points, info)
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
        if cfg.a_translation not in ("equivariant", "canonical"):
            raise ValueError(f"a_translation {cfg.a_translation!r}; valid: canonical, equivariant")
        if cfg.a_translation == "canonical":
            h = cfg.head_hidden
            # B is already canonical, so a plain point MLP + max pool on it keeps A's equivariance intact
            self.b_points = nn.Sequential(nn.Linear(3, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, 2 * h))
            self.t_canon = nn.Sequential(nn.LayerNorm(2 * h + self.encoder.d_inv + d_ctx), nn.Linear(2 * h + self.encoder.d_inv + d_ctx, h),
                                         nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, 3))

    def forward(self, points_a: torch.Tensor, points_b_canon: torch.Tensor, info: AxisInfo | None = None) -> PoseOutput:
        s = self.cfg.input_scale
        x, c = _centre(points_a)
        enc_a: EncoderOutput = self.encoder(x * s)
        enc_b: EncoderOutput = self.context(points_b_canon * s)
        scale = 2.0 * torch.sigmoid(self.to_scale(enc_b.invariant))  # [B, C]
        per_point = self.post(fuse_channels(enc_a.points, scale))  # [B, N, 3, C]
        g = per_point.mean(dim=1)  # [B, 3, C]
        inv = torch.cat([enc_a.invariant, enc_b.invariant], dim=-1)
        R, off = self.heads(g, inv, per_point, info)
        if self.cfg.a_translation == "canonical":
            b_feat = self.b_points(points_b_canon * s).max(dim=1).values
            t_canon = self.t_canon(torch.cat([b_feat, inv], dim=-1))  # A's centroid, canonical frame, scaled units
            off = -(R @ t_canon[..., None])[..., 0]  # canonical origin minus centroid, observed frame
        return PoseOutput(R, off / s, c)


class TwoStepNet(nn.Module):
    """Both branches. Train them separately (``net.branch_b``, ``net.branch_a`` with ground-truth
    canonical B); :meth:`forward` chains them with the predicted B pose, as at test."""

    def __init__(self, cfg: TwoStepConfig = TwoStepConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.branch_b = BranchB(cfg)
        self.branch_a = BranchA(cfg)
        if cfg.joint:
            self.branch_b.encoder = self.branch_a.encoder  # "the same encoder extracts E_B"

    def context_b(self, points_b: torch.Tensor, pose_b: PoseOutput | None) -> torch.Tensor:
        """What Branch A sees of B: B in its canonical frame by ``pose_b`` (two-step) or, for the joint
        ablation, B's observed cloud centred on its centroid."""
        if self.cfg.joint:
            return _centre(points_b)[0]
        return canonicalize(points_b, pose_b)

    def forward(self, points_a: torch.Tensor, points_b: torch.Tensor, info_a: AxisInfo | None = None,
                info_b: AxisInfo | None = None) -> tuple[PoseOutput, PoseOutput]:
        """Observed clouds ``[B, N, 3]`` each -> ``(pose_a, pose_b)``; A's pose uses B canonicalised by pose_b."""
        pose_b = self.branch_b(points_b, info_b)
        pose_a = self.branch_a(points_a, self.context_b(points_b, pose_b).detach(), info_a)
        return pose_a, pose_b

    def training_poses(self, batch: dict) -> tuple[PoseOutput, PoseOutput]:
        """Poses for the loss on a training batch (``training.make_batch``): Branch A gets B in its
        *ground-truth* canonical pose (the paper's two-step training), or B as observed (joint)."""
        pose_b = self.branch_b(batch["pts_b"], batch["info_b"])
        ctx = self.context_b(batch["pts_b"], pose_b) if self.cfg.joint else batch["canon_b"]
        return self.branch_a(batch["pts_a"], ctx, batch["info_a"]), pose_b

    @torch.no_grad()
    def predict(self, points_a: torch.Tensor, points_b: torch.Tensor, info_a: AxisInfo | None = None,
                info_b: AxisInfo | None = None) -> tuple[PoseOutput, PoseOutput]:
        """As :meth:`forward` without gradients (call ``model.eval()`` first, by the project's rule)."""
        return self.forward(points_a, points_b, info_a, info_b)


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
