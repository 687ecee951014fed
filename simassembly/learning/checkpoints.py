"""Checkpoint files of the pose networks: the format tag and the loader (the one home of both).

A checkpoint is a torch file holding a dict: ``format`` (:data:`FORMAT`), ``arch``, ``model_config``,
``state_dict`` (float16 or float32 tensors) and ``info`` (training data, symmetry layouts per task,
budgets). ``python -m simassembly.train`` writes them with a model card beside each.

Loading never runs code from the file: ``torch.load(weights_only=True)`` accepts tensors, dicts, lists,
tuples, strings, numbers and booleans only, which is all a checkpoint holds. A file that needs anything
else (a pickled class, a ``__reduce__`` payload) is refused as unsafe.
"""

from __future__ import annotations

import hashlib
import io
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import CheckpointError

FORMAT = "simassembly-twobytwo-v1"


@dataclass(frozen=True)
class NetworkKind:
    """What a checkpoint's network is, as the training flags name it (``python -m simassembly.train``)."""

    arch: str  # "twostep" | "se3assembly"
    encoder: str | None = None  # twostep only: "vn_dgcnn" | "dgcnn" | "pointnet"
    single_scale: bool | None = None  # twostep only: one kNN scale
    joint: bool | None = None  # twostep only: w/o two-step

    def describe(self) -> str:
        if self.arch != "twostep":
            return f"arch {self.arch}"
        return (f"arch twostep ({self.encoder} encoder, {'single' if self.single_scale else 'two'}-scale, "
                f"{'joint prediction' if self.joint else 'two-step'})")


def _available(path: Path) -> str:
    if not path.parent.is_dir():
        return "none"
    return ", ".join(sorted(p.name for p in path.parent.glob("*.pt") if not p.name.endswith(".ckpt.pt"))) or "none"


def read_checkpoint(path: Path) -> tuple[dict, str]:
    """(payload, SHA-256 hex of the file's bytes): the file is read once, so the digest is of what was loaded.

    Raises :class:`CheckpointError` for a missing, unreadable, corrupt, unsafe or foreign file.
    """
    import pickle

    import torch

    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint {path} does not exist; checkpoints in {path.parent}: {_available(path)}")
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} is not a regular file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"checkpoint {path} cannot be read: {exc.strerror or exc}") from exc
    digest = hashlib.sha256(data).hexdigest()
    try:
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        # the weights-only unpickler names the first global it refused: a class or callable, not data
        m = re.search(r"Unsupported global: GLOBAL (\S+)", str(exc))
        why = f"it asks to call or build {m.group(1)}" if m else str(exc).strip().splitlines()[-1][:200]
        raise CheckpointError(f"checkpoint {path} is unsafe or corrupt and was not loaded: a checkpoint holds only "
                              f"tensors and plain data, but {why}" if m else
                              f"checkpoint {path} is unsafe or corrupt and was not loaded ({why})") from exc
    except Exception as exc:  # torch raises many types for a truncated/corrupt file
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torch file: {type(exc).__name__}: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f"checkpoint {path} is not a {FORMAT} file (format: {found!r})")
    for key, kind in (("model_config", dict), ("state_dict", dict)):
        if not isinstance(payload.get(key), kind):
            raise CheckpointError(f"checkpoint {path} has no {key} dict")
    if not isinstance(payload.get("info", {}), dict):
        raise CheckpointError(f"checkpoint {path}: its info is not a dict")
    return payload, digest


def network_kind(payload: dict, path: Path | str = "") -> NetworkKind:
    """The network a checkpoint payload holds (checkpoints before the baselines carry no arch: two-step)."""
    from .models import config_from_dict

    arch = payload.get("arch", "twostep")
    try:
        cfg = config_from_dict(arch, dict(payload["model_config"]))
    except Exception as exc:  # an unknown arch or config key is the file's fault
        raise CheckpointError(f"checkpoint {path}: {exc}") from exc
    if arch != "twostep":
        return NetworkKind(arch)
    return NetworkKind(arch, encoder=cfg.encoder, single_scale=len(tuple(cfg.k)) == 1, joint=bool(cfg.joint))


def checkpoint_tasks(payload: dict) -> list[str]:
    """The tasks a checkpoint was trained on: ``info["tasks"]``, else the keys of its symmetry layouts."""
    info = payload.get("info", {})
    tasks = info.get("tasks") or list(info.get("layouts", {}))
    return [str(t) for t in tasks]


def network_from_payload(payload: dict, path: Path):
    """The network in eval mode with the payload's weights (float16 stored, float32 in memory)."""
    from .models import build_network, config_from_dict

    try:
        arch = payload.get("arch", "twostep")
        net = build_network(arch, config_from_dict(arch, dict(payload["model_config"])))
        net.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in payload["state_dict"].items()})
    except (KeyError, TypeError, RuntimeError, ValueError, AttributeError) as exc:
        raise CheckpointError(f"checkpoint {path} does not match the network: {exc}") from exc
    except CheckpointError:
        raise
    except Exception as exc:  # UnknownNameError for an unknown arch is a ConfigError: here it is the file's fault
        raise CheckpointError(f"checkpoint {path}: {exc}") from exc
    net.eval()
    return net


def load_checkpoint(path: Path):
    """(network in eval mode, payload, SHA-256 hex of the file) from a checkpoint file."""
    payload, digest = read_checkpoint(path)
    return network_from_payload(payload, Path(path)), payload, digest


def load_network(path: Path):
    """(network in eval mode, its payload) from a checkpoint file; CheckpointError names what is wrong."""
    net, payload, _ = load_checkpoint(path)
    return net, payload
