"""Hostile checkpoints: no code runs from a file, and a file must be the network and the task that were asked."""

from __future__ import annotations

import hashlib
import pickle
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from simassembly.errors import CheckpointError, ConfigError  # noqa: E402
from simassembly.learning.checkpoints import FORMAT, read_checkpoint  # noqa: E402
from simassembly.policies.learned import LEARNED, POLICY_ROOT, LearnedPosePolicy, checkpoint_dir  # noqa: E402
from simassembly.tasks import task_names  # noqa: E402


class _Touch:
    """Unpickling this calls open(marker, "w"): a file appears if the loader runs code from the checkpoint."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _malicious(path: Path, marker: Path) -> Path:
    payload = {"format": FORMAT, "arch": "twostep", "model_config": {"n_points": 256}, "state_dict": {},
               "info": {"tasks": ["bread"], "layouts": {"bread": {"a": [0, 0, 0], "b": [0, 0, 0]}}},
               "evil": _Touch(marker)}
    torch.save(payload, path)
    return path


def test_a_crafted_pickle_runs_no_code(tmp_path):
    marker = tmp_path / "pwned"
    bad = _malicious(tmp_path / "bread.pt", marker)
    # the file is armed: an unsafe load would run it (checked on a copy, in a folder of its own)
    armed = tmp_path / "armed"
    torch.load(_malicious(tmp_path / "copy.pt", armed), weights_only=False)
    assert armed.exists()
    for load in (lambda: read_checkpoint(bad), lambda: LearnedPosePolicy("twobytwo", task="bread", checkpoint=bad)):
        with pytest.raises(CheckpointError, match="unsafe"):
            load()
        assert not marker.exists()


def test_the_shipped_checkpoints_load_safely():
    """Every shipped file holds tensors and plain data only: the weights-only loader takes them all."""
    files = sorted(POLICY_ROOT.rglob("*.pt"))
    assert len(files) >= 25
    for f in files:
        payload, digest = read_checkpoint(f)
        assert payload["format"] == FORMAT and digest == hashlib.sha256(f.read_bytes()).hexdigest()


def test_every_learned_policy_loads_its_own_checkpoints():
    for name in LEARNED:
        for task in task_names():  # every task a shipped checkpoint covers
            if (checkpoint_dir(name) / f"{task}.pt").exists():
                pol = LearnedPosePolicy(name, task=task)
                assert pol.fingerprint == hashlib.sha256(pol.path.read_bytes()).hexdigest()


@pytest.mark.parametrize("policy, checkpoint, asked, found", [
    ("twobytwo", "se3assembly/bread.pt", "arch twostep", "arch se3assembly"),
    ("se3assembly", "twobytwo/bread.pt", "arch se3assembly", "arch twostep"),
    ("twobytwo", "ablations/pointnet/bread.pt", "vn_dgcnn encoder", "pointnet encoder"),
    ("twobytwo-joint", "ablations/twobytwo/bread.pt", "joint prediction", "two-step"),
    ("twobytwo-single-scale", "twobytwo/bread.pt", "single-scale", "two-scale"),
    ("twobytwo-dgcnn", "ablations/single-scale/bread.pt", "dgcnn encoder", "vn_dgcnn encoder"),
])
def test_the_network_must_be_the_policy_asked_for(policy, checkpoint, asked, found):
    with pytest.raises(CheckpointError) as exc:
        LearnedPosePolicy(policy, task="bread", checkpoint=POLICY_ROOT / checkpoint)
    msg = str(exc.value)
    assert f"--policy {policy}" in msg and asked in msg and found in msg and checkpoint in msg


def test_the_checkpoint_must_cover_the_task():
    with pytest.raises(CheckpointError, match=r"--task bread: .*twobytwo/cup\.pt was trained on cup, not on bread"):
        LearnedPosePolicy("twobytwo", task="bread", checkpoint=POLICY_ROOT / "twobytwo" / "cup.pt")
    multi = POLICY_ROOT / "twobytwo" / "all.pt"
    assert LearnedPosePolicy("twobytwo", task="bread", checkpoint=multi).layout  # a multi-task file covering bread
    with pytest.raises(CheckpointError, match="trained on cup, flower, bread, plug, not on bottle"):
        LearnedPosePolicy("twobytwo", task="bottle", checkpoint=multi)
    with pytest.raises(CheckpointError, match="several tasks.*--task"):
        LearnedPosePolicy("twobytwo", checkpoint=multi)  # no task asked: ambiguous


def test_foreign_and_broken_files(tmp_path):
    plain = tmp_path / "plain.pt"
    torch.save({"weights": torch.zeros(3)}, plain)
    with pytest.raises(CheckpointError, match=f"not a {FORMAT} file"):
        read_checkpoint(plain)
    half = tmp_path / "half.pt"
    data = (POLICY_ROOT / "twobytwo" / "cup.pt").read_bytes()
    half.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt"):
        read_checkpoint(half)
    with pytest.raises(CheckpointError, match="not a regular file"):
        read_checkpoint(tmp_path)
    raw = tmp_path / "raw.pt"
    raw.write_bytes(pickle.dumps({"format": FORMAT}, protocol=2))  # a bare legacy pickle, no weights
    with pytest.raises(CheckpointError):
        read_checkpoint(raw)


def test_constructor_arguments():
    with pytest.raises(ConfigError, match="unknown learned policy 'nope'.*twobytwo"):
        LearnedPosePolicy("nope", task="cup")
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ConfigError, match="threads"):
            LearnedPosePolicy("twobytwo", task="cup", threads=bad)
