"""SE(3)-Assembly baseline (Wu et al., ICCV 2023) in this package's pose convention: joint prediction.

Both objects go through one shared VN-DGCNN encoder (single scale, as the
paper's VN-DGCNN) giving an equivariant global feature ``F_X [B, 3, C]`` each.
Cross-object correlation as in the paper: each object's invariant channel
correlation ``G_X = F_X^T F_X [C, C]`` (unchanged by a rotation of X), summed
over the pair, mixes the channels of *both* objects' equivariant features,
``F_X G`` — still equivariant in X alone, since G is invariant. A VN regressor
then outputs per object two vectors for the rotation (Gram-Schmidt, the
paper's 6D head) and one vector for the translation offset. Both poses come
out of one forward pass: there is no step that puts B in its canonical frame
before A's pose is predicted (the 2BY2 paper's point of difference).

Fairness to the baseline, on our symmetric objects: the first Gram-Schmidt
vector is placed on the object's category symmetry axis (the same category
layout the 2BY2 network gets), so a continuous symmetry is handled; what the
baseline does not have is 2BY2's second-moment head for discrete symmetry
(:func:`twostep.symmetric_frame`), nor Branch A's canonical B.

Outputs are :class:`twostep.PoseOutput` (same convention, same loss).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .encoders import make_encoder
from .twostep import AxisInfo, PoseOutput, _centre, symmetric_frame
from .vn import VNLinear, VNLinearLeakyReLU


@dataclass(frozen=True)
class SE3AssemblyConfig:
    """Sizes (CPU-sized, comparable to :class:`twostep.TwoStepConfig`). ``k``: the encoder's kNN size."""

    n_points: int = 256
    k: int = 16
    channels: int = 16
    n_layers: int = 3
    feat_channels: int = 32
    input_scale: float = 10.0
    lambda_rot: float = 1.0
    lambda_trans: float = 10.0

    @staticmethod
    def tiny() -> SE3AssemblyConfig:
        return SE3AssemblyConfig(n_points=64, k=8, channels=6, n_layers=2, feat_channels=8)


def _no_discrete(info: AxisInfo) -> AxisInfo:
    """The layout with the discrete flag cleared: plain Gram-Schmidt for every object."""
    return AxisInfo(info.primary, info.continuous, torch.zeros_like(info.discrete))


class SE3AssemblyNet(nn.Module):
    """``forward(points_a, points_b) -> (pose_a, pose_b)`` jointly; A's pose is in B's canonical frame."""

    def __init__(self, cfg: SE3AssemblyConfig = SE3AssemblyConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = make_encoder("vn_dgcnn", (cfg.k,), cfg.channels, cfg.n_layers, cfg.feat_channels, True)
        c = self.encoder.c_out
        # invariant correlation -> channel mixing matrix (low rank in the middle: c*c is 1024 for c = 32)
        self.corr = nn.Sequential(nn.LayerNorm(c * c), nn.Linear(c * c, 64), nn.ReLU(), nn.Linear(64, c * c))
        nn.init.zeros_(self.corr[-1].weight)
        nn.init.zeros_(self.corr[-1].bias)
        # one regressor per role (A: the fitting part, B: the receiving part), as parts differ in kind
        self.regressors = nn.ModuleList(
            nn.Sequential(VNLinearLeakyReLU(2 * c, c), VNLinearLeakyReLU(c, c), VNLinear(c, 3)) for _ in range(2))

    def forward(self, points_a: torch.Tensor, points_b: torch.Tensor, info_a: AxisInfo | None = None,
                info_b: AxisInfo | None = None) -> tuple[PoseOutput, PoseOutput]:
        s = self.cfg.input_scale
        (xa, ca), (xb, cb) = _centre(points_a), _centre(points_b)
        Bn = xa.shape[0]
        enc = self.encoder(torch.cat([xa, xb], dim=0) * s)  # shared weights, one pass
        F = enc.global_  # [2B, 3, C]
        G = F.transpose(1, 2) @ F  # [2B, C, C], invariant per object
        G = G[:Bn] + G[Bn:]  # the pair's correlation
        c = F.shape[-1]
        mix = torch.eye(c, dtype=F.dtype) + self.corr(G.reshape(Bn, -1)).reshape(Bn, c, c)
        mix = torch.cat([mix, mix], dim=0)
        h = torch.cat([F, F @ mix], dim=-1)  # [2B, 3, 2C]
        poses = []
        for role, (h_x, cen, info) in enumerate(((h[:Bn], ca, info_a), (h[Bn:], cb, info_b))):
            v = self.regressors[role](h_x)  # [B, 3, 3]
            info = _no_discrete(info or AxisInfo.default(Bn))
            R = symmetric_frame(v[..., 0], v[..., 1], torch.zeros(Bn, 1, 3, dtype=v.dtype), info)
            poses.append(PoseOutput(R, v[..., 2] / s, cen))
        return poses[0], poses[1]

    @torch.no_grad()
    def predict(self, points_a: torch.Tensor, points_b: torch.Tensor, info_a: AxisInfo | None = None,
                info_b: AxisInfo | None = None) -> tuple[PoseOutput, PoseOutput]:
        return self.forward(points_a, points_b, info_a, info_b)

    def training_poses(self, batch: dict) -> tuple[PoseOutput, PoseOutput]:
        """Poses to put in the loss for a training batch (see ``training.make_batch``): one joint pass."""
        return self.forward(batch["pts_a"], batch["pts_b"], batch["info_a"], batch["info_b"])
