"""Learning code: rotation math, VN layer equivariance, encoders, the two-step network, its loss.

Tiny configs, N <= 128, float64 for the equivariance checks.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from simassembly import geometry as geo  # noqa: E402
from simassembly.learning import rotations as rot  # noqa: E402
from simassembly.learning import vn  # noqa: E402
from simassembly.learning.encoders import DGCNNEncoder, PointNetEncoder, VNDGCNNEncoder, VNEdgeConv, knn_indices  # noqa: E402
from simassembly.learning.twostep import (  # noqa: E402
    BranchA,
    BranchB,
    PoseOutput,
    TwoStepConfig,
    TwoStepNet,
    canonicalize,
    fuse_channels,
    pose_loss,
    pose_to_matrix,
    targets_from_matrix,
)

D = torch.float64
# One thread: with the 2 cores shared, 2 intra-op threads spin against other
# processes and run these tiny ops ~50x slower (measured).
torch.set_num_threads(1)


@pytest.fixture
def gen() -> torch.Generator:
    return torch.Generator().manual_seed(0)


def _cloud(gen: torch.Generator, B: int = 2, N: int = 64, scale=(0.1, 0.05, 0.02)) -> torch.Tensor:
    """Anisotropic blobs [B, N, 3] [m], so poses are well defined."""
    return torch.randn(B, N, 3, generator=gen, dtype=D) * torch.tensor(scale, dtype=D)


def _rotate(points: torch.Tensor, Q: torch.Tensor) -> torch.Tensor:
    return points @ Q.transpose(-1, -2)


def _perturb(module: torch.nn.Module, gen: torch.Generator, s: float = 0.3) -> torch.nn.Module:
    """Make zero-initialised parts (head coefficients, fusion scales) non-trivial."""
    with torch.no_grad():
        for p in module.parameters():
            p.add_(s * torch.randn(p.shape, generator=gen, dtype=p.dtype))
    return module


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).detach().abs().max() / (b.detach().abs().max() + 1e-30))


# ------------------------------------------------------------------ rotations
def test_quaternion_round_trip_and_sign(gen):
    R = rot.random_rotation(64, generator=gen, dtype=D)
    q = rot.matrix_to_quat_wxyz(R)
    assert torch.all(q[:, 0] >= 0)
    assert torch.allclose(rot.quat_wxyz_to_matrix(q), R, atol=1e-12)
    assert torch.allclose(rot.quat_wxyz_to_matrix(-q), R, atol=1e-12)  # q and -q: same rotation
    # near 180 deg (w ~ 0) the best-conditioned branch is taken
    R180 = rot.axis_angle_to_matrix(torch.tensor([1.0, 2.0, 3.0], dtype=D), math.pi)
    assert torch.allclose(rot.quat_wxyz_to_matrix(rot.matrix_to_quat_wxyz(R180)), R180, atol=1e-12)
    # agrees with the numpy half
    Rn = R[0].numpy()
    assert np.allclose(rot.matrix_to_quat_wxyz(R[0]).numpy(), geo.matrix_to_quat_wxyz(Rn), atol=1e-12)
    assert np.allclose(rot.quat_wxyz_to_matrix(q[0]).numpy(), geo.quat_wxyz_to_matrix(q[0].numpy()), atol=1e-12)


def test_random_rotation_is_proper_and_uniform(gen):
    R = rot.random_rotation(4000, generator=gen, dtype=D)
    eye = torch.eye(3, dtype=D)
    assert torch.allclose(R.transpose(-1, -2) @ R, eye.expand_as(R), atol=1e-12)
    assert torch.allclose(torch.linalg.det(R), torch.ones(4000, dtype=D), atol=1e-12)
    # Haar measure: E[R] = 0, and the angle density (1 - cos)/pi has mean pi/2 + 2/pi
    assert float(R.mean(0).abs().max()) < 0.05
    assert abs(float(rot.rotation_angle(R).mean()) - (math.pi / 2 + 2 / math.pi)) < 0.05


def test_rotation_angle_matches_numpy_and_has_finite_gradients(gen):
    R = rot.random_rotation(8, generator=gen, dtype=D)
    for Ri in R:
        assert abs(float(rot.rotation_angle(Ri)) - geo.rotation_angle(Ri.numpy())) < 1e-10
    for M in (torch.eye(3, dtype=D), rot.rot_z(math.pi, dtype=D)):
        M = M.clone().requires_grad_(True)
        rot.rotation_angle(M).backward()
        assert torch.isfinite(M.grad).all()
    assert float(rot.rotation_angle(torch.eye(3, dtype=D))) < 1e-5


def test_gram_schmidt_is_equivariant_rotation(gen):
    v1, v2 = torch.randn(2, 5, 3, generator=gen, dtype=D)
    R = rot.gram_schmidt(v1, v2)
    assert torch.allclose(R.transpose(-1, -2) @ R, torch.eye(3, dtype=D).expand_as(R), atol=1e-12)
    assert torch.allclose(torch.linalg.det(R), torch.ones(5, dtype=D))
    Q = rot.random_rotation(5, generator=gen, dtype=D)
    R2 = rot.gram_schmidt((Q @ v1[..., None])[..., 0], (Q @ v2[..., None])[..., 0])
    assert torch.allclose(R2, Q @ R, atol=1e-12)


def test_symmetric_geodesic_matches_numpy(gen):
    syms = [geo.Symmetry(), geo.Symmetry.from_annotation({"rotation": {"z": 0}}),
            geo.Symmetry.from_annotation({"mirror": ["x", "y"]}),
            geo.Symmetry.from_annotation({"rotation": {"z": 0, "x": 2}})]
    R_est = rot.random_rotation(len(syms), generator=gen, dtype=D)
    R_true = rot.random_rotation(len(syms), generator=gen, dtype=D)
    ang = rot.symmetric_geodesic(R_est, R_true, rot.SymmetryBatch.from_symmetries(syms, dtype=D))
    for i, s in enumerate(syms):
        assert abs(float(ang[i]) - s.rotation_error(R_est[i].numpy(), R_true[i].numpy())) < 1e-9


# ----------------------------------------------------------------- VN layers
def _vn_equivariance(layer, x: torch.Tensor, Q: torch.Tensor) -> float:
    """Q applied to the 3-axis of [B, N, 3, C] features (Q: [B, 3, 3])."""
    Qx = torch.einsum("bij,bnjc->bnic", Q, x)
    return _rel(layer(Qx), torch.einsum("bij,bnjc->bnic", Q, layer(x)))


def test_vn_layers_equivariant(gen):
    x = torch.randn(2, 16, 3, 5, generator=gen, dtype=D)
    Q = rot.random_rotation(2, generator=gen, dtype=D)
    for layer in (vn.VNLinear(5, 7), vn.VNLeakyReLU(5), vn.VNLinearLeakyReLU(5, 4)):
        assert _vn_equivariance(layer.double(), x, Q) < 1e-12
    assert _vn_equivariance(lambda t: vn.vn_mean_pool(t, dim=1)[:, None], x, Q) < 1e-12
    std = vn.VNStdFeature(8).double()
    x8 = torch.randn(2, 16, 3, 8, generator=gen, dtype=D)
    inv, frame = std(x8)
    inv2, frame2 = std(torch.einsum("bij,bnjc->bnic", Q, x8))
    assert _rel(inv2, inv) < 1e-10
    assert _rel(frame2, torch.einsum("bij,bnjc->bnic", Q, frame)) < 1e-10
    assert torch.allclose(vn.vn_norm(x), x.norm(dim=-2), atol=1e-9)


def test_vn_leaky_relu_blends_as_specified():
    x = torch.tensor([[-1.0, 1.0, 0.0]], dtype=D).T  # one channel, [3, 1]
    d = torch.tensor([[1.0, 0.0, 0.0]], dtype=D).T
    out = vn.vn_leaky_relu(x, d, 0.2)  # x.d < 0: the d-component is removed, blended 0.2 with x
    assert torch.allclose(out[:, 0], torch.tensor([-0.2, 1.0, 0.0], dtype=D), atol=1e-5)
    assert torch.allclose(vn.vn_leaky_relu(-x, d, 0.2), -x)  # x.d > 0 passes


def test_edge_conv_fast_path_equals_literal(gen):
    ec = VNEdgeConv(3, 5).double()
    x = torch.randn(2, 20, 3, 3, generator=gen, dtype=D)
    idx = knn_indices(x.reshape(2, 20, -1), 6)
    assert torch.allclose(ec(x, idx), ec.forward_naive(x, idx), atol=1e-12)


# ------------------------------------------------------------------ encoders
@pytest.mark.parametrize("k,dynamic", [((4, 8), True), ((8,), True), ((4, 8), False)])
def test_vn_dgcnn_encoder_equivariant_and_invariant(gen, k, dynamic):
    enc = VNDGCNNEncoder(k=k, channels=6, n_layers=2, c_out=8, dynamic=dynamic).double()
    x = _cloud(gen) * 10
    Q = rot.random_rotation(2, generator=gen, dtype=D)
    out, out_r = enc(x), enc(_rotate(x, Q))
    assert out.global_.shape == (2, 3, 8) and out.invariant.shape == (2, enc.d_inv)
    assert _rel(out_r.global_, Q @ out.global_) < 1e-9
    assert _rel(out_r.points, torch.einsum("bij,bnjc->bnic", Q, out.points)) < 1e-9
    assert _rel(out_r.invariant, out.invariant) < 1e-6


def test_baseline_encoders_share_the_interface(gen):
    x = _cloud(gen).float() * 10
    for enc in (PointNetEncoder(hidden=16, c_out=8), DGCNNEncoder(k=8, channels=12, n_layers=2, c_out=8)):
        out = enc(x)
        assert out.points.shape == (2, 64, 3, 8) and out.global_.shape == (2, 3, 8)
        assert out.invariant.shape == (2, enc.d_inv)
    cfg = TwoStepConfig.tiny()
    for kind in ("pointnet", "dgcnn"):
        from dataclasses import replace
        pose = BranchB(replace(cfg, encoder=kind))(x)
        assert torch.isfinite(pose.R_obs_canon).all()


# ------------------------------------------------------------------ branches
def test_branch_b_equivariant_and_translation_free(gen):
    net = _perturb(BranchB(TwoStepConfig.tiny()).double(), gen)
    x = _cloud(gen)
    Q = rot.random_rotation(2, generator=gen, dtype=D)
    p, p_rot = net(x), net(_rotate(x, Q))
    assert _rel(p_rot.R_obs_canon, Q @ p.R_obs_canon) < 1e-5
    assert _rel(p_rot.offset, (Q @ p.offset[..., None])[..., 0]) < 1e-5
    # the canonical-side quantities are invariant
    assert _rel(p_rot.t_canon, p.t_canon) < 1e-5
    p_sh = net(x + torch.tensor([0.3, -1.0, 2.0], dtype=D))
    assert _rel(p_sh.R_obs_canon, p.R_obs_canon) < 1e-9 and _rel(p_sh.offset, p.offset) < 1e-9


@pytest.mark.parametrize("a_translation", ["equivariant", "canonical"])
def test_branch_a_equivariant_in_a_only(gen, a_translation):
    from dataclasses import replace

    net = _perturb(BranchA(replace(TwoStepConfig.tiny(), a_translation=a_translation)).double(), gen)
    a, b_canon = _cloud(gen, scale=(0.03, 0.02, 0.01)), _cloud(gen) + torch.tensor([0, 0, 0.05], dtype=D)
    Q = rot.random_rotation(2, generator=gen, dtype=D)
    p, p_rot = net(a, b_canon), net(_rotate(a, Q) + 0.7, b_canon)
    assert _rel(p_rot.R_obs_canon, Q @ p.R_obs_canon) < 1e-5
    assert _rel(p_rot.offset, (Q @ p.offset[..., None])[..., 0]) < 1e-5
    # B's context matters (it is not ignored)
    p_other = net(a, _cloud(gen))
    assert _rel(p_other.R_obs_canon, p.R_obs_canon) > 1e-3


def test_channel_fusion_keeps_equivariance_unlike_released_fusion(gen):
    E = torch.randn(2, 10, 3, 4, generator=gen, dtype=D)
    s = torch.rand(2, 4, generator=gen, dtype=D) + 0.5
    Q = rot.random_rotation(2, generator=gen, dtype=D)
    rotate = lambda t: torch.einsum("bij,bnjc->bnic", Q, t)  # noqa: E731
    assert _rel(fuse_channels(rotate(E), s), rotate(fuse_channels(E, s))) < 1e-12
    # released 2BY2: a different invariant scalar per x/y/z component
    s_xyz = torch.rand(2, 3, 4, generator=gen, dtype=D) + 0.5
    released = lambda t: t * s_xyz[:, None]  # noqa: E731
    assert _rel(released(rotate(E)), rotate(released(E))) > 0.1


def test_pose_conventions_round_trip(gen):
    """PoseOutput -> M_X -> targets -> the same rotation and offset; canonicalize agrees with M_X."""
    pts = _cloud(gen) + torch.tensor([0.4, 0.1, 0.2], dtype=D)
    R = rot.random_rotation(2, generator=gen, dtype=D)
    pose = PoseOutput(R, torch.randn(2, 3, generator=gen, dtype=D) * 0.05, pts.mean(1))
    M = pose.to_matrix()
    R_t, off_t = targets_from_matrix(M, pose.centroid.numpy())
    assert np.allclose(R_t, R.numpy()) and np.allclose(off_t, pose.offset.numpy())
    canon = canonicalize(pts, pose).numpy()
    for i in range(2):
        assert np.allclose(geo.transform_points(M[i], pts[i].numpy()), canon[i])
        # the canonical origin is at centroid + offset in the observed frame
        assert np.allclose(geo.transform_points(M[i], (pose.centroid + pose.offset)[i].numpy()[None]), 0, atol=1e-12)
    assert np.allclose(pose_to_matrix(pose.R_canon_obs.numpy(), pose.t_canon.numpy(), pose.centroid.numpy()), M)


def test_two_step_net_chains_branches(gen):
    net = TwoStepNet(TwoStepConfig.tiny()).eval()
    a, b = _cloud(gen).float(), _cloud(gen).float()
    pose_a, pose_b = net.predict(a, b)
    assert pose_a.R_obs_canon.shape == (2, 3, 3) and pose_b.to_matrix().shape == (2, 4, 4)


# ---------------------------------------------------------------------- loss
def test_loss_zero_at_truth_symmetric_and_finite_gradients(gen):
    R_gt = rot.random_rotation(3, generator=gen, dtype=D)
    off = torch.randn(3, 3, generator=gen, dtype=D)
    zsym = geo.Symmetry.from_annotation({"rotation": {"z": 0}})
    for sym in (None, zsym, [None, zsym, geo.Symmetry.from_annotation({"mirror": ["x", "y"]})]):
        assert float(pose_loss(PoseOutput(R_gt, off, off), R_gt, off, sym).total) < 1e-5
    spun = R_gt @ rot.rot_z(torch.tensor([0.3, 1.7, 3.0], dtype=D), dtype=D)
    assert float(pose_loss(PoseOutput(spun, off, off), R_gt, off, zsym).total) < 1e-5
    assert float(pose_loss(PoseOutput(spun, off, off), R_gt, off, None).rot) > 0.2
    flip = geo.Symmetry.from_annotation({"mirror": ["x", "y"]})  # 180 deg about z
    assert float(pose_loss(PoseOutput(R_gt @ rot.rot_z(math.pi, dtype=D), off, off), R_gt, off, flip).rot) < 1e-5
    # gradients at zero error and at 180 deg, for each kind of symmetry
    for R0 in (R_gt, R_gt @ rot.axis_angle_to_matrix(torch.tensor([1.0, 0.0, 0.0], dtype=D), math.pi)):
        for sym in (None, zsym, flip):
            Rp = R0.clone().requires_grad_(True)
            op = off.clone().requires_grad_(True)
            pose_loss(PoseOutput(Rp, op, off), R_gt, off, sym).total.backward()
            assert torch.isfinite(Rp.grad).all() and torch.isfinite(op.grad).all()


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_tiny_model_overfits(gen):
    torch.manual_seed(0)
    cfg = TwoStepConfig.tiny()
    net = BranchB(cfg)
    shapes = _cloud(gen, B=4, N=64).float()
    R_gt = rot.random_rotation(4, generator=gen)
    off_gt = torch.randn(4, 3, generator=gen) * 0.03
    # observed = shape placed by R_gt; the canonical origin sits at centroid + offset
    obs = shapes @ R_gt.transpose(1, 2)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    losses = []
    for _ in range(100):
        terms = pose_loss(net(obs), R_gt, off_gt, None, cfg.lambda_rot, cfg.lambda_trans)
        opt.zero_grad()
        terms.total.backward()
        opt.step()
        losses.append(terms.total.item())
    assert min(losses[-10:]) < losses[0] / 5, (losses[0], losses[-10:])
