"""The learned policy: trains end to end on a tiny set, loads from its checkpoint, sees arrays only."""

import subprocess
import sys

import numpy as np
import pytest

from simassembly.errors import CheckpointError
from simassembly.eval.datasets import build_dataset, dataset_path, load_training_data
from simassembly.eval.trial import run_trial
from simassembly.learning.training import TrainConfig, train
from simassembly.learning.twostep import TwoStepConfig
from simassembly.policies import make_policy
from simassembly.policies.base import Policy
from simassembly.policies.learned import CHECKPOINT_DIR, TwoByTwoPolicy
from simassembly.tasks import get_task, task_names


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    data_dir = tmp_path_factory.mktemp("data")
    task = get_task("cup")
    data = build_dataset(task, "train", 3, n_points=128, progress=False)
    np.savez(dataset_path(data_dir, "cup", "train"), **data)
    out = tmp_path_factory.mktemp("pol")
    cfg = TrainConfig(tasks=("cup",), name="tiny", minutes=5.0, max_steps=3, batch=2, save_every=2, threads=1,
                      model=TwoStepConfig.tiny())
    info = train(cfg, load_training_data(cfg.tasks, data_dir), out)
    assert info["steps"] == 3 and (out / "tiny.ckpt.pt").exists() and (out / "tiny.md").exists()
    return out / "tiny.pt"


def test_policy_predicts_rigid_poses_from_arrays(tiny_checkpoint):
    import hashlib

    policy = TwoByTwoPolicy(checkpoint=tiny_checkpoint)
    assert policy.fingerprint == hashlib.sha256(tiny_checkpoint.read_bytes()).hexdigest()
    rng = np.random.default_rng(0)
    pred = policy.predict(rng.normal(size=(300, 3)) * 0.05, rng.normal(size=(500, 3)) * 0.05 + 0.4)
    for M in (pred.m_a, pred.m_b):
        assert M.shape == (4, 4) and np.allclose(M[:3, :3] @ M[:3, :3].T, np.eye(3), atol=1e-5)
        assert np.allclose(M[3], [0, 0, 0, 1])
    again = policy.predict(rng.normal(size=(300, 3)) * 0.05, rng.normal(size=(500, 3)) * 0.05 + 0.4)
    assert not np.allclose(again.m_a, pred.m_a)


def test_training_resumes_from_its_checkpoint(tiny_checkpoint):
    import torch

    # the resume file holds tensors and plain data only: it loads without running any code
    state = torch.load(tiny_checkpoint.with_name("tiny.ckpt.pt"), weights_only=True)
    assert state["step"] == 2 and "optim" in state and "rng" in state


def test_missing_and_corrupt_checkpoints(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        TwoByTwoPolicy(checkpoint=tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="corrupt"):
        TwoByTwoPolicy(checkpoint=bad)
    with pytest.raises(CheckpointError, match="no task"):
        make_policy("twobytwo")


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_policy_modules_do_not_import_the_simulator():
    code = ("import sys, simassembly.policies.learned, simassembly.learning.twostep; "
            "bad = [m for m in ('mujoco', 'simassembly.sim.scene', 'simassembly.eval.trial') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


class Recorder(Policy):
    """Wraps a learned policy and records exactly what predict() is handed."""

    name = "recorder"

    def __init__(self, inner):
        self.inner, self.calls = inner, []

    def predict(self, *args, **kwargs):
        self.calls.append((args, kwargs))
        return self.inner.predict(*args, **kwargs)


@pytest.mark.slow
def test_trial_hands_the_learned_policy_clouds_only(tiny_checkpoint):
    rec = Recorder(TwoByTwoPolicy(checkpoint=tiny_checkpoint))
    r = run_trial(get_task("cup"), rec, seed=0)
    (args, kwargs), = rec.calls
    assert kwargs == {} and len(args) == 2
    for cloud in args:
        assert type(cloud) is np.ndarray and cloud.ndim == 2 and cloud.shape[1] == 3 and len(cloud) >= 256
    assert r.success or r.failure in {"unreachable", "missed_grasp", "dropped", "not_released", "not_settled",
                                      "pose_out_of_tolerance", "lid_not_seated", "unstable"}  # a named outcome


SHIPPED = [CHECKPOINT_DIR / f"{t}.pt" for t in task_names() if (CHECKPOINT_DIR / f"{t}.pt").exists()]


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED, reason="no shipped checkpoints")
def test_shipped_checkpoints_end_to_end():
    """Every shipped per-task checkpoint runs a robot trial and beats chance on B's pose."""
    for path in SHIPPED:
        task = path.stem
        r = run_trial(get_task(task), make_policy("twobytwo", task=task), seed=0)
        assert np.isfinite(r.pred_err_b_mm) and np.isfinite(r.pred_err_a_mm)
        assert r.pred_err_b_deg < 45.0, f"{task}: B's rotation error {r.pred_err_b_deg:.0f} deg is no better than chance"
