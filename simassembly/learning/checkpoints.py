"""Checkpoint files of the pose networks: the format tag and the loader (the one home of both).

A checkpoint is a torch file holding a dict: ``format`` (:data:`FORMAT`), ``arch``, ``model_config``,
``state_dict`` (float16 or float32 tensors) and ``info`` (training data, symmetry layouts per task,
budgets). ``python -m simassembly.train`` writes them with a model card beside each.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import CheckpointError

FORMAT = "simassembly-twobytwo-v1"


def load_network(path: Path):
    """(network in eval mode, its payload) from a checkpoint file; CheckpointError names what is wrong."""
    import torch

    from .models import build_network, config_from_dict

    if not path.exists():
        avail = sorted(p.name for p in path.parent.glob("*.pt") if not p.name.endswith(".ckpt.pt")) \
            if path.parent.exists() else []
        raise CheckpointError(f"checkpoint {path} does not exist; checkpoints in {path.parent}: "
                              f"{', '.join(avail) or 'none'}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many types for a truncated/corrupt file
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torch file: {type(exc).__name__}: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {path} is not a {FORMAT} file")
    try:
        arch = payload.get("arch", "twostep")  # checkpoints before the baselines carry no arch: two-step
        net = build_network(arch, config_from_dict(arch, dict(payload["model_config"])))
        net.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in payload["state_dict"].items()})
    except (KeyError, TypeError, RuntimeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path} does not match the network: {exc}") from exc
    net.eval()
    return net, payload
