"""Point-cloud encoders behind one interface: VN-DGCNN (one or two kNN scales), PointNet, DGCNN.

Input: a cloud ``[B, N, 3]`` (already centred and scaled by the caller).
Output: :class:`EncoderOutput` with

* ``points``   ``[B, N, 3, C]`` per-point vector features (equivariant for VN),
* ``global_``  ``[B, 3, C]`` their mean over points (equivariant for VN),
* ``invariant`` ``[B, D]`` scalar features (SO(3)-invariant for VN).

``C = encoder.c_out`` and ``D = encoder.d_inv``. The PointNet and DGCNN
encoders are *not* equivariant: they reshape scalar features into the same
``[.., 3, C]`` shape so that the heads are shared (for ablations).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ..errors import ConfigError, UnknownNameError
from .vn import NEG_SLOPE, VNLinearLeakyReLU, VNStdFeature, vn_leaky_relu


@dataclass
class EncoderOutput:
    points: torch.Tensor  # [B, N, 3, C]
    global_: torch.Tensor  # [B, 3, C]
    invariant: torch.Tensor  # [B, D]


# ------------------------------------------------------------------------ graph
@torch.no_grad()
def knn_indices(feat: torch.Tensor, k: int) -> torch.Tensor:
    """Indices ``[B, N, k]`` of the k nearest neighbours (self included) of each row of ``feat [B, N, D]``.

    Rotation invariant for VN features flattened over (3, C): a rotation is
    orthogonal on the flattened vector, so distances do not change.
    """
    sq = (feat * feat).sum(-1)
    dist = sq[:, :, None] - 2.0 * feat @ feat.transpose(1, 2) + sq[:, None, :]
    return dist.topk(k, dim=-1, largest=False, sorted=True).indices


def gather_neighbours(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``x [B, N, *F]``, ``idx [B, N, k]`` -> ``[B, N, k, *F]``."""
    B, N = x.shape[:2]
    flat = x.reshape(B * N, -1)
    base = torch.arange(B, device=x.device)[:, None, None] * N
    out = flat[(idx + base).reshape(-1)]
    return out.reshape(*idx.shape, *x.shape[2:])


class VNEdgeConv(nn.Module):
    """VN edge convolution: VNLinearLeakyReLU on ``[x_j - x_i, x_i]`` (2 C_in vector channels), mean over j.

    Computed without building the 2 C_in-channel edge tensor: the linear map and
    the ReLU directions are linear, so ``W [x_j - x_i, x_i] = W1 x_j + (W2 - W1) x_i``
    runs per point and only the nonlinearity runs per edge. :meth:`forward_naive`
    is the literal version (for tests).
    """

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.layer = VNLinearLeakyReLU(2 * c_in, c_out)
        self.c_in, self.c_out = c_in, c_out

    def forward(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        W = self.layer.linear.map.weight  # [C_out, 2 C_in]
        U = self.layer.act.direction.weight  # [C_out, C_out]
        W1, W2 = W[:, : self.c_in], W[:, self.c_in :]
        Wd = W2 - W1
        w_nb = torch.cat([W1, U @ W1], dim=0)  # applied to x_j: (y, d) parts
        w_ct = torch.cat([Wd, U @ Wd], dim=0)  # applied to x_i
        nb = gather_neighbours(x @ w_nb.T, idx)  # [B, N, k, 3, 2 C_out]
        yd = nb + (x @ w_ct.T)[:, :, None]
        y, d = yd[..., : self.c_out], yd[..., self.c_out :]
        return vn_leaky_relu(y, d, NEG_SLOPE).mean(dim=2)

    def forward_naive(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        xj = gather_neighbours(x, idx)
        xi = x[:, :, None].expand_as(xj)
        return self.layer(torch.cat([xj - xi, xi], dim=-1)).mean(dim=2)


# ---------------------------------------------------------------- VN-DGCNN
class VNDGCNNEncoder(nn.Module):
    """Vector Neuron DGCNN, one branch per kNN size in ``k`` (two-scale when ``len(k) == 2``).

    Each branch: ``n_layers`` VN edge-conv layers of ``channels`` vector
    channels; the first graph on coordinates, later graphs dynamic in feature
    space (``dynamic=False``: every layer on the coordinate graph, ~4 fewer
    top-k searches per encoder, the main CPU cost at batch 1). The branches'
    layer outputs are concatenated and mixed by one more VN layer to ``c_out``
    channels. Invariant feature: :class:`VNStdFeature` on ``[point feature,
    global mean]`` per point, then mean and max over points, flattened:
    ``d_inv = 2 * (2 c_out) * 3``.
    """

    def __init__(self, k: tuple[int, ...] = (8, 16), channels: int = 16, n_layers: int = 3, c_out: int = 32,
                 dynamic: bool = True) -> None:
        super().__init__()
        if not k or any(int(v) < 1 for v in k):
            raise ConfigError(f"k must be a non-empty tuple of positive neighbour counts, got {k!r}")
        self.k = tuple(int(v) for v in k)
        self.dynamic = dynamic
        self.branches = nn.ModuleList(
            nn.ModuleList(VNEdgeConv(1 if i == 0 else channels, channels) for i in range(n_layers)) for _ in self.k
        )
        self.mix = VNLinearLeakyReLU(len(self.k) * n_layers * channels, c_out)
        self.std = VNStdFeature(2 * c_out)
        self.c_out = c_out
        self.d_inv = 2 * 2 * c_out * 3

    def forward(self, pts: torch.Tensor) -> EncoderOutput:
        x0 = pts[..., None]  # [B, N, 3, 1]
        B, N = pts.shape[:2]
        k_max = min(max(self.k), N)
        idx0 = knn_indices(pts, k_max)  # sorted: the first k columns are the k-NN
        feats = []
        for k, layers in zip(self.k, self.branches, strict=True):
            k = min(k, N)
            x = x0
            for i, layer in enumerate(layers):
                idx = knn_indices(x.reshape(B, N, -1), k) if i > 0 and self.dynamic else idx0[..., :k]
                x = layer(x, idx)
                feats.append(x)
        point_feat = self.mix(torch.cat(feats, dim=-1))  # [B, N, 3, c_out]
        glob = point_feat.mean(dim=1)
        inv, _ = self.std(torch.cat([point_feat, glob[:, None].expand_as(point_feat)], dim=-1))  # [B, N, 2c, 3]
        inv = inv.reshape(B, N, -1)
        invariant = torch.cat([inv.mean(dim=1), inv.amax(dim=1)], dim=-1)
        return EncoderOutput(points=point_feat, global_=glob, invariant=invariant)


# ------------------------------------------------- non-equivariant ablations
class PointNetEncoder(nn.Module):
    """Small PointNet (shared MLP, max pooling); not equivariant. Features reshaped to ``[.., 3, c_out]``."""

    def __init__(self, hidden: int = 64, c_out: int = 32) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(3, hidden), nn.ReLU(), nn.Linear(hidden, 2 * hidden), nn.ReLU())
        self.to_vec = nn.Linear(2 * hidden, 3 * c_out)
        self.c_out, self.d_inv = c_out, 2 * hidden

    def forward(self, pts: torch.Tensor) -> EncoderOutput:
        h = self.mlp(pts)  # [B, N, 2h]
        B, N = pts.shape[:2]
        point_feat = self.to_vec(h).reshape(B, N, 3, self.c_out)
        return EncoderOutput(point_feat, point_feat.mean(dim=1), h.amax(dim=1))


class DGCNNEncoder(nn.Module):
    """Small scalar DGCNN (edge MLP on ``[x_j - x_i, x_i]``, max over neighbours, dynamic graph); not equivariant."""

    def __init__(self, k: int = 16, channels: int = 48, n_layers: int = 3, c_out: int = 32) -> None:
        super().__init__()
        self.k = k
        self.layers = nn.ModuleList(
            nn.Sequential(nn.Linear(2 * (3 if i == 0 else channels), channels), nn.LeakyReLU(NEG_SLOPE))
            for i in range(n_layers)
        )
        self.to_vec = nn.Linear(n_layers * channels, 3 * c_out)
        self.c_out, self.d_inv = c_out, n_layers * channels

    def forward(self, pts: torch.Tensor) -> EncoderOutput:
        B, N = pts.shape[:2]
        k = min(self.k, N)
        x, feats = pts, []
        for layer in self.layers:
            idx = knn_indices(x, k)
            xj = gather_neighbours(x, idx)
            xi = x[:, :, None].expand_as(xj)
            x = layer(torch.cat([xj - xi, xi], dim=-1)).amax(dim=2)
            feats.append(x)
        h = torch.cat(feats, dim=-1)
        point_feat = self.to_vec(h).reshape(B, N, 3, self.c_out)
        return EncoderOutput(point_feat, point_feat.mean(dim=1), h.amax(dim=1))


ENCODERS = ("vn_dgcnn", "pointnet", "dgcnn")


def make_encoder(kind: str, k: tuple[int, ...], channels: int, n_layers: int, c_out: int,
                 dynamic: bool = True) -> nn.Module:
    """Encoder by name (one of :data:`ENCODERS`)."""
    if kind == "vn_dgcnn":
        return VNDGCNNEncoder(k=k, channels=channels, n_layers=n_layers, c_out=c_out, dynamic=dynamic)
    if kind == "pointnet":
        return PointNetEncoder(hidden=4 * channels, c_out=c_out)
    if kind == "dgcnn":
        return DGCNNEncoder(k=max(k), channels=3 * channels, n_layers=n_layers, c_out=c_out)
    raise UnknownNameError("encoder", kind, ENCODERS)
