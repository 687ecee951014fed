"""Learned pose networks as policies: camera clouds in, M_A and M_B out.

One class serves every learned policy (the 2BY2 network, its ablations, the
SE(3)-Assembly baseline); they differ by checkpoint folder, listed in
:data:`LEARNED`. Checkpoints are ``<folder>/<task>.pt`` (``python -m
simassembly.train``), each with a model card ``<task>.md``; a checkpoint path
may be given instead. Inference: each cloud is thinned to the network's point
count by farthest-point sampling (seeded, so a trial repeats), then the
network's ``predict``: for the two-step network Branch B predicts B's pose, B's
cloud is moved to canonical by that *predicted* pose and Branch A predicts A's
pose from it (the paper's test-time two-step). torch is imported here only,
when the policy is made.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..data import policies_dir
from ..errors import CheckpointError, ConfigError, UnknownNameError
from .base import Policy, PosePrediction

POLICY_ROOT = policies_dir()
CHECKPOINT_DIR = POLICY_ROOT / "twobytwo"


@dataclass(frozen=True)
class LearnedSpec:
    """A learned policy: where its checkpoints live and the ``simassembly.train`` flags that make them."""

    folder: str  # relative to policies/
    train_flags: str
    description: str


#: Every learned policy. ``twobytwo`` is the shipped network (trained on a time budget); the others are the
#: comparison set, trained by ``python -m simassembly.train_baselines`` on a fixed step budget.
LEARNED: dict[str, LearnedSpec] = {
    "twobytwo": LearnedSpec("twobytwo", "", "2BY2 two-step, two-scale VN-DGCNN (shipped, time budget)"),
    "twobytwo-matched": LearnedSpec("ablations/twobytwo", "", "2BY2 two-step, two-scale VN-DGCNN (matched budget)"),
    "twobytwo-single-scale": LearnedSpec("ablations/single-scale", "--single-scale", "2BY2, single-scale VN-DGCNN"),
    "twobytwo-dgcnn": LearnedSpec("ablations/dgcnn", "--encoder dgcnn", "2BY2, DGCNN encoder (not equivariant)"),
    "twobytwo-pointnet": LearnedSpec("ablations/pointnet", "--encoder pointnet", "2BY2, PointNet encoder (not equivariant)"),
    "twobytwo-joint": LearnedSpec("ablations/joint", "--joint", "2BY2 w/o two-step (joint prediction)"),
    "se3assembly": LearnedSpec("se3assembly", "--arch se3assembly", "SE(3)-Assembly baseline (joint, correlation)"),
}


def checkpoint_dir(policy: str) -> Path:
    return POLICY_ROOT / LEARNED[policy].folder


def checkpoint_path(task: str | None, checkpoint: str | Path | None, folder: Path = CHECKPOINT_DIR) -> Path:
    if checkpoint:
        return Path(checkpoint)
    if not task:
        raise CheckpointError(f"{folder.name}: no task to choose a checkpoint for; pass --checkpoint PATH")
    return folder / f"{task}.pt"


def expected_network(policy: str):
    """The network a learned policy's checkpoints must hold, read from its spec's ``train_flags``
    (the ``python -m simassembly.train`` defaults where a flag is absent)."""
    import argparse
    import shlex

    from ..learning.checkpoints import NetworkKind

    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--arch", default="twostep")
    p.add_argument("--encoder", default="vn_dgcnn")
    p.add_argument("--single-scale", action="store_true")
    p.add_argument("--joint", action="store_true")
    flags, _ = p.parse_known_args(shlex.split(LEARNED[policy].train_flags))  # other flags do not change the network
    if flags.arch != "twostep":
        return NetworkKind(flags.arch)
    return NetworkKind("twostep", encoder=flags.encoder, single_scale=flags.single_scale, joint=flags.joint)


class LearnedPosePolicy(Policy):
    """Any checkpoint of :mod:`simassembly.learning.training` as a policy.

    The checkpoint must hold the network the policy ``name`` is (its ``LEARNED`` spec's training flags: an
    SE(3)-Assembly file is not ``twobytwo``) and, when ``task`` is given, must have been trained on that
    task; else :class:`CheckpointError` names both what was asked and what the file is. ``fingerprint`` is
    the SHA-256 (hex) of the checkpoint file's bytes, read once with the weights. ``threads``: torch CPU
    threads, an integer >= 1.
    """

    def __init__(self, name: str = "twobytwo", task: str | None = None, checkpoint: str | Path | None = None,
                 threads: int = 1):
        if name not in LEARNED:
            raise UnknownNameError("learned policy", name, LEARNED)
        if isinstance(threads, bool) or not isinstance(threads, int | np.integer) or threads < 1:
            raise ConfigError(f"threads={threads!r}: expected an integer >= 1")
        if task is not None and (not isinstance(task, str) or not task):
            raise ConfigError(f"task={task!r}: expected a task name")
        import torch

        torch.set_num_threads(int(threads))  # 1 thread beats 2 on these shared CPUs (docs/guides/training.md, "The network")
        self.name = name
        self.path = checkpoint_path(task, checkpoint, checkpoint_dir(name))
        from ..learning.checkpoints import checkpoint_tasks, network_kind, read_checkpoint

        if checkpoint is None and task is not None and not self.path.exists():  # a task nobody trained this policy on
            trained = sorted(q.stem for q in self.path.parent.glob("*.pt") if not q.name.endswith(".ckpt.pt"))
            raise CheckpointError(f"policy {name!r} has no checkpoint for task {task!r} (it has: {', '.join(trained) or 'none'}); "
                                  f"train one (python -m simassembly.train --task {task} {LEARNED[name].train_flags}".rstrip()
                                  + "), give --checkpoint PATH, or measure the pipeline's ceiling with --policy oracle")

        payload, self.fingerprint = read_checkpoint(self.path)
        kind, want = network_kind(payload, self.path), expected_network(name)
        if kind != want:
            raise CheckpointError(f"--policy {name} expects {want.describe()}, but checkpoint {self.path} "
                                  f"holds {kind.describe()}; use the policy that matches the file, or a checkpoint "
                                  f"from {checkpoint_dir(name)}")
        tasks = checkpoint_tasks(payload)
        layouts = payload.get("info", {}).get("layouts", {})
        if task is not None:
            if task not in tasks:
                raise CheckpointError(f"--task {task}: checkpoint {self.path} was trained on "
                                      f"{', '.join(tasks) or 'no recorded task'}, not on {task}")
            if task not in layouts:
                raise CheckpointError(f"checkpoint {self.path} has no symmetry layout for task {task!r}; "
                                      f"it has layouts for: {', '.join(sorted(layouts)) or 'none'}")
            self.layout = layouts[task]
        elif len(layouts) == 1:  # no task asked: a single-task file is unambiguous
            self.layout = next(iter(layouts.values()))
        else:
            raise CheckpointError(f"checkpoint {self.path} covers several tasks ({', '.join(sorted(layouts)) or 'none'}); "
                                  "say which with --task")
        from ..learning.checkpoints import network_from_payload

        self.net, self.payload = network_from_payload(payload, self.path), payload
        self.n_points = int(self.payload["model_config"]["n_points"])

    def _thin(self, cloud: np.ndarray) -> np.ndarray:
        from ..pointclouds import farthest_point_sample

        return farthest_point_sample(np.asarray(cloud, dtype=np.float64), self.n_points, np.random.default_rng(0))

    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray) -> PosePrediction:
        import torch

        from ..learning.twostep import AxisInfo

        pa = torch.as_tensor(self._thin(cloud_a)[None], dtype=torch.float32)
        pb = torch.as_tensor(self._thin(cloud_b)[None], dtype=torch.float32)
        info_a, info_b = (AxisInfo.batch([tuple(self.layout[o])]) for o in ("a", "b"))
        pose_a, pose_b = self.net.predict(pa, pb, info_a, info_b)
        return PosePrediction(m_a=pose_a.to_matrix()[0], m_b=pose_b.to_matrix()[0])


class TwoByTwoPolicy(LearnedPosePolicy):
    """The shipped 2BY2 network (``policies/twobytwo/<task>.pt``)."""

    def __init__(self, task: str | None = None, checkpoint: str | Path | None = None, threads: int = 1):
        super().__init__("twobytwo", task, checkpoint, threads)
