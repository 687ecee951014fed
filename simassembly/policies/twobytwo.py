"""The paper's two-step equivariant network as a policy: camera clouds in, M_A and M_B out.

Checkpoints are ``policies/twobytwo/<name>.pt`` (``python -m simassembly.train``),
each with a model card ``<name>.md``. The policy picks ``<task>.pt`` unless a
checkpoint path is given. Inference: each cloud is thinned to the network's
point count by farthest-point sampling (seeded, so a trial repeats), Branch B
predicts B's pose, B's cloud is moved to canonical by that *predicted* pose
and Branch A predicts A's pose from it (the paper's test-time two-step).
torch is imported here only, when the policy is made.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import CheckpointError
from .base import Policy, PosePrediction

CHECKPOINT_DIR = Path(__file__).resolve().parents[2] / "policies" / "twobytwo"
FORMAT = "simassembly-twobytwo-v1"


def checkpoint_path(task: str | None, checkpoint: str | Path | None) -> Path:
    if checkpoint:
        return Path(checkpoint)
    if not task:
        raise CheckpointError("twobytwo: no task to choose a checkpoint for; pass --checkpoint PATH")
    return CHECKPOINT_DIR / f"{task}.pt"


def load_network(path: Path):
    """(TwoStepNet in eval mode, its payload) from a checkpoint file; CheckpointError names what is wrong."""
    import torch

    from ..learning.twostep import TwoStepConfig, TwoStepNet

    if not path.exists():
        avail = sorted(p.name for p in CHECKPOINT_DIR.glob("*.pt")) if CHECKPOINT_DIR.exists() else []
        raise CheckpointError(f"checkpoint {path} does not exist; shipped checkpoints: {', '.join(avail) or 'none'}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many types for a truncated/corrupt file
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torch file: {type(exc).__name__}: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {path} is not a {FORMAT} file")
    try:
        cfg_dict = dict(payload["model_config"])
        for key in ("k", "context_k"):
            cfg_dict[key] = tuple(cfg_dict[key])
        net = TwoStepNet(TwoStepConfig(**cfg_dict))
        net.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in payload["state_dict"].items()})
    except (KeyError, TypeError, RuntimeError) as exc:
        raise CheckpointError(f"checkpoint {path} does not match the network: {exc}") from exc
    net.eval()
    return net, payload


class TwoByTwoPolicy(Policy):
    name = "twobytwo"

    def __init__(self, task: str | None = None, checkpoint: str | Path | None = None, threads: int = 1):
        import torch

        torch.set_num_threads(threads)  # 1 thread beats 2 on these shared CPUs (DESIGN.md §7)
        self.path = checkpoint_path(task, checkpoint)
        self.net, self.payload = load_network(self.path)
        self.n_points = int(self.payload["model_config"]["n_points"])
        layouts = self.payload.get("info", {}).get("layouts", {})
        if task is not None and task in layouts:
            self.layout = layouts[task]
        elif len(layouts) == 1:
            self.layout = next(iter(layouts.values()))
        else:
            raise CheckpointError(f"checkpoint {self.path} has no symmetry layout for task {task!r}; "
                                  f"it covers: {', '.join(sorted(layouts)) or 'none'}")

    def _thin(self, cloud: np.ndarray) -> np.ndarray:
        from ..pointclouds import farthest_point_sample

        return farthest_point_sample(np.asarray(cloud, dtype=np.float64), self.n_points, np.random.default_rng(0))

    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray) -> PosePrediction:
        import torch

        pa = torch.as_tensor(self._thin(cloud_a)[None], dtype=torch.float32)
        pb = torch.as_tensor(self._thin(cloud_b)[None], dtype=torch.float32)
        from ..learning.twostep import AxisInfo

        info_a, info_b = (AxisInfo.batch([tuple(self.layout[o])]) for o in ("a", "b"))
        pose_a, pose_b = self.net.predict(pa, pb, info_a, info_b)
        return PosePrediction(m_a=pose_a.to_matrix()[0], m_b=pose_b.to_matrix()[0])
