"""The comparison networks: SE(3)-Assembly baseline and the 2BY2 ablations (tiny configs, float64)."""

from __future__ import annotations

from dataclasses import replace

import pytest

torch = pytest.importorskip("torch")

from simassembly.learning import rotations as rot  # noqa: E402
from simassembly.learning.models import arch_of, build_network, config_from_dict  # noqa: E402
from simassembly.learning.se3assembly import SE3AssemblyConfig, SE3AssemblyNet  # noqa: E402
from simassembly.learning.twostep import AxisInfo, TwoStepConfig, TwoStepNet  # noqa: E402

D = torch.float64
torch.set_num_threads(1)


def _cloud(gen, B=2, N=64, scale=(0.1, 0.05, 0.02)):
    return torch.randn(B, N, 3, generator=gen, dtype=D) * torch.tensor(scale, dtype=D)


def _perturb(module, gen, s=0.3):
    with torch.no_grad():
        for p in module.parameters():
            p.add_(s * torch.randn(p.shape, generator=gen, dtype=p.dtype))
    return module


def _rel(a, b):
    a, b = a.detach(), b.detach()
    return float((a - b).norm() / max(float(b.norm()), 1e-12))


@pytest.fixture
def gen():
    return torch.Generator().manual_seed(1)


def test_se3assembly_equivariant_per_object_and_uses_the_other_object(gen):
    """Rotating A alone rotates A's predicted pose and leaves B's; rotating B alone likewise; the
    correlation makes A's pose depend on B's shape (it is a joint predictor)."""
    net = _perturb(SE3AssemblyNet(SE3AssemblyConfig.tiny()).double(), gen)
    a, b = _cloud(gen, scale=(0.03, 0.02, 0.01)), _cloud(gen) + 0.4
    Qa, Qb = rot.random_rotation(2, generator=gen, dtype=D), rot.random_rotation(2, generator=gen, dtype=D)
    pa, pb = net(a, b)
    pa2, pb2 = net(a @ Qa.transpose(-1, -2) - 0.2, b @ Qb.transpose(-1, -2))
    assert _rel(pa2.R_obs_canon, Qa @ pa.R_obs_canon) < 1e-5
    assert _rel(pa2.offset, (Qa @ pa.offset[..., None])[..., 0]) < 1e-5
    assert _rel(pb2.R_obs_canon, Qb @ pb.R_obs_canon) < 1e-5
    assert _rel(pb2.offset, (Qb @ pb.offset[..., None])[..., 0]) < 1e-5
    pa3, _ = net(a, _cloud(gen, scale=(0.05, 0.05, 0.1)))
    assert _rel(pa3.R_obs_canon, pa.R_obs_canon) > 1e-3


def test_se3assembly_first_axis_on_the_symmetry_axis(gen):
    net = _perturb(SE3AssemblyNet(SE3AssemblyConfig.tiny()).double(), gen)
    info = AxisInfo.batch([(2, True, False), (0, False, True)])
    pa, _ = net(_cloud(gen), _cloud(gen), info, info)
    R = pa.R_obs_canon
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=D).expand(2, 3, 3), atol=1e-9)
    assert torch.allclose(torch.det(R), torch.ones(2, dtype=D))


def test_joint_ablation_shares_the_encoder_and_skips_canonical_b(gen):
    cfg = replace(TwoStepConfig.tiny(), joint=True)
    net = _perturb(TwoStepNet(cfg).double(), gen)
    assert net.branch_a.encoder is net.branch_b.encoder
    a, b = _cloud(gen, scale=(0.03, 0.02, 0.01)), _cloud(gen) + 0.3
    Q = rot.random_rotation(2, generator=gen, dtype=D)
    pa, pb = net(a, b)
    # rotating A and B together rotates both poses: B's invariants do not see the rotation
    pa2, pb2 = net(a @ Q.transpose(-1, -2), b @ Q.transpose(-1, -2))
    assert _rel(pa2.R_obs_canon, Q @ pa.R_obs_canon) < 1e-5 and _rel(pb2.R_obs_canon, Q @ pb.R_obs_canon) < 1e-5
    # what Branch A sees of B is B as observed (centred), not B canonicalised by its predicted pose
    ctx = net.context_b(b, pb)
    assert torch.allclose(ctx, b - b.mean(1, keepdim=True))
    two_step = TwoStepNet(TwoStepConfig.tiny()).double()
    assert two_step.branch_a.encoder is not two_step.branch_b.encoder
    assert not torch.allclose(two_step.context_b(b, pb), ctx)


@pytest.mark.parametrize("kind", ["pointnet", "dgcnn"])
def test_non_equivariant_ablations_are_not_equivariant(gen, kind):
    """The PointNet/DGCNN ablations really lack equivariance (so they need SO(3) augmentation)."""
    net = _perturb(TwoStepNet(replace(TwoStepConfig.tiny(), encoder=kind)).double(), gen)
    b = _cloud(gen)
    Q = rot.random_rotation(2, generator=gen, dtype=D)
    _, pb = net(_cloud(gen), b)
    _, pb2 = net(_cloud(gen), b @ Q.transpose(-1, -2))
    assert _rel(pb2.R_obs_canon, Q @ pb.R_obs_canon) > 1e-3


@pytest.mark.parametrize("cfg", [SE3AssemblyConfig.tiny(), replace(TwoStepConfig.tiny(), joint=True, k=(16,))])
def test_config_round_trip_through_a_checkpoint_dict(cfg):
    from dataclasses import asdict

    arch = arch_of(cfg)
    back = config_from_dict(arch, {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(cfg).items()})
    assert back == cfg
    net = build_network(arch, back)
    net2 = build_network(arch, back)
    net2.load_state_dict(net.state_dict())
    with pytest.raises(TypeError, match="unknown"):
        config_from_dict(arch, {**asdict(cfg), "bogus": 1})
