"""Train the two-step pose network on a task's dataset (or several tasks'): resumable, time-budgeted.

    python -m simassembly.train --task bread [--minutes 20] [--out runs/train]
    python -m simassembly.train --task cup,flower --task bread,plug --name all   # multi-task

Reads ``data/<task>_train.npz`` (``python -m simassembly.dataset``; ``--data`` names other folders, repeat it
to train on a mix). A checkpoint is written every ``--save-every`` steps to ``<out>/<name>.ckpt.pt``; rerunning
the same command resumes it. The final weights go to ``<out>/<name>.pt`` with a model card ``<out>/<name>.md``.
The training itself is :mod:`simassembly.learning.training`; this front end parses, calls and prints.

The default ``--out`` is ``runs/train`` under the current folder: training never replaces a shipped checkpoint
(``policies/<policy>/``) unless ``--out`` names that folder. Run the result with ``run --checkpoint
runs/train/<name>.pt``: its results carry the checkpoint's fingerprint, not the shipped model's.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .cli import add_task_argument, tasks_of
from .errors import SimAssemblyError
from .eval.datasets import DEFAULT_DIR, load_training_data
from .learning.training import TrainConfig, model_config, output_paths, train
from .tasks import get_task, is_task_path

DEFAULT_OUT = Path("runs/train")  # the user's folder: shipped checkpoints are replaced only when --out names them


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m simassembly.train",
                                description="Train a pose network (2BY2 two-step, its ablations, or the SE(3)-Assembly baseline).")
    add_task_argument(p, "a task, or several (multi-task)", required=True)
    p.add_argument("--name", default=None, help="checkpoint name [the task names joined by _]")
    p.add_argument("--minutes", type=float, default=20.0, help="training time budget [20]")
    p.add_argument("--max-steps", type=int, default=100_000, help="a cap on the optimiser steps, whatever the budget [100000]")
    p.add_argument("--batch", type=int, default=8, help="training pairs per step [8]")
    p.add_argument("--lr", type=float, default=1e-3, help="peak learning rate of the schedule [0.001]")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads [2]")
    p.add_argument("--save-every", type=int, default=100, help="steps between resume files [100]")
    p.add_argument("--data", type=Path, action="append", default=None,
                   help=f"a folder of datasets; repeat it to train on a mix (e.g. exact and noisy clouds) [{DEFAULT_DIR}]")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"folder of the checkpoints [{DEFAULT_OUT}]")
    p.add_argument("--arch", default="twostep", choices=("twostep", "se3assembly"),
                   help="network: the 2BY2 two-step network or the SE(3)-Assembly baseline [twostep]")
    p.add_argument("--encoder", default="vn_dgcnn", choices=("vn_dgcnn", "pointnet", "dgcnn"),
                   help="twostep encoder (ablation: pointnet, dgcnn) [vn_dgcnn]")
    p.add_argument("--single-scale", action="store_true", help="ablation: one kNN scale (k=16)")
    p.add_argument("--joint", action="store_true", help="ablation: joint prediction, no canonical-B step")
    p.add_argument("--init", default=None, help="fine-tune: start from this finished checkpoint's weights")
    p.add_argument("--steps", type=int, default=None,
                   help="fixed step budget (LR schedule over steps; --minutes is then a cap)")
    p.add_argument("--a-translation", default="equivariant", choices=("equivariant", "canonical"),
                   help="Branch A's translation head [equivariant]")
    return p


def config_of(a: argparse.Namespace) -> TrainConfig:
    """The run the flags ask for (every value checked: a bad one raises ``ConfigError`` before any data is read)."""
    # each task loaded (an unknown one is refused here); a task file by path is known by its name from here on
    # (datasets and checkpoints are named by it)
    tasks = tuple(spec.name if is_task_path(t) else t for t in tasks_of(a) for spec in [get_task(t)])
    model = model_config(a.arch, encoder=a.encoder, single_scale=a.single_scale, joint=a.joint, a_translation=a.a_translation)
    return TrainConfig(tasks=tasks, name=a.name or "_".join(tasks), minutes=a.minutes, max_steps=a.max_steps,
                       batch=a.batch, lr=a.lr, threads=a.threads, save_every=a.save_every, steps=a.steps, init=a.init,
                       model=model)


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    try:
        cfg = config_of(a)
        output_paths(a.out, cfg.name)  # a bad --out fails before any data is read
        info = train(cfg, load_training_data(cfg.tasks, a.data or [DEFAULT_DIR]), a.out)
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({k: v for k, v in info.items() if k != "history"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
