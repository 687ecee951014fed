"""Vector Neuron layers (Deng et al., ICCV 2021) in a channels-last layout.

A VN feature is a set of C 3-vectors per element, stored as ``[..., 3, C]``
(points: ``[B, N, 3, C]``; edges: ``[B, N, k, 3, C]``; global: ``[B, 3, C]``).
A rotation R acts on the ``3`` axis: ``x -> R @ x``. Channel mixing is an
``nn.Linear(C_in, C_out, bias=False)`` over the contiguous last dimension,
which is what makes this layout fast on CPU (docs/guides/training.md, "The network"). Norms are written
``((x*x).sum(-2) + eps).sqrt()``: ``torch.norm(dim=...)`` dominated run time.

Every layer here is rotation equivariant (invariant for :class:`VNStdFeature`'s
second output) and positively homogeneous of degree 1 in its input, and
there is no BatchNorm: outputs do not depend on the batch, so train and eval
mode agree (``model.eval()`` is still the rule for evaluation).
"""

from __future__ import annotations

import torch
from torch import nn

EPS = 1e-6  # added to squared norms in denominators (VN-LeakyReLU), as in the VN paper
NEG_SLOPE = 0.2


def vn_norm(x: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Length of each vector channel: ``[..., 3, C] -> [..., C]`` (invariant)."""
    return ((x * x).sum(dim=-2) + eps).sqrt()


class VNLinear(nn.Module):
    """``[..., 3, C_in] -> [..., 3, C_out]``: channel mixing without bias (a bias would break equivariance)."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.map = nn.Linear(c_in, c_out, bias=False)
        # variance 1/c_in keeps vector lengths ~constant through layers (torch's default
        # shrinks them ~3x per layer, and a bias-free homogeneous net cannot recover offsets' scale)
        nn.init.normal_(self.map.weight, std=c_in**-0.5)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.map(x)


def vn_leaky_relu(x: torch.Tensor, d: torch.Tensor, negative_slope: float = NEG_SLOPE) -> torch.Tensor:
    """VN leaky ReLU of features ``x`` against directions ``d`` (same shape ``[..., 3, C]``).

    Where ``x . d >= 0`` x passes; otherwise its component along d is removed;
    the result is blended with x by ``negative_slope``.
    """
    # slope*x + (1-slope)*(x if x.d >= 0 else x - (x.d/|d|^2) d), folded into one
    # coefficient on d: no full-size where/blend tensors (this runs per edge).
    dot = (x * d).sum(dim=-2, keepdim=True)
    d2 = (d * d).sum(dim=-2, keepdim=True)
    coef = dot.clamp(max=0.0) * ((1.0 - negative_slope) / (d2 + EPS))
    return x - coef * d


class VNLeakyReLU(nn.Module):
    """VN leaky ReLU with a learned direction per channel (``d = U x``), slope 0.2."""

    def __init__(self, channels: int, negative_slope: float = NEG_SLOPE) -> None:
        super().__init__()
        self.direction = nn.Linear(channels, channels, bias=False)
        self.negative_slope = negative_slope

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return vn_leaky_relu(x, self.direction(x), self.negative_slope)


class VNLinearLeakyReLU(nn.Module):
    """VNLinear then VNLeakyReLU: ``[..., 3, C_in] -> [..., 3, C_out]``."""

    def __init__(self, c_in: int, c_out: int, negative_slope: float = NEG_SLOPE) -> None:
        super().__init__()
        self.linear = VNLinear(c_in, c_out)
        self.act = VNLeakyReLU(c_out, negative_slope)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.linear(x))


def vn_mean_pool(x: torch.Tensor, dim: int) -> torch.Tensor:
    """Mean over an element axis (neighbours or points), e.g. ``[B, N, k, 3, C] -> [B, N, 3, C]`` with dim=2."""
    return x.mean(dim=dim)


class VNStdFeature(nn.Module):
    """Invariant features through a learned equivariant frame.

    ``x [..., 3, C]`` -> VN layers C -> C/2 -> C/4 -> a linear map to 3 vectors,
    the frame ``F [..., 3, 3]`` (columns are its vectors, not orthonormalised);
    invariant ``x^T F [..., C, 3]`` (``(R x)^T (R F) = x^T F``).
    Returns ``(invariant [..., C, 3], frame [..., 3, 3])``.
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        c2, c4 = max(channels // 2, 1), max(channels // 4, 1)
        self.net = nn.Sequential(VNLinearLeakyReLU(channels, c2), VNLinearLeakyReLU(c2, c4))
        self.to_frame = VNLinear(c4, 3)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        frame = self.to_frame(self.net(x))
        inv = x.transpose(-1, -2) @ frame
        return inv, frame
