"""Pose-learning data: pairs from a task's shape seeds, as full surface clouds and as the cameras see them.

    python -m simassembly.dataset --task bread --split train --shapes 200 [--out data/]

For each shape seed (train split by default; never test shapes for training):

* *full* clouds: ``n_points`` sampled evenly over each part's surface in the
  canonical assembled frame, then moved by a uniformly random rotation and a
  random offset — the paper's 1024 x 3 inputs;
* *camera* clouds: the pair placed in a trial scene at a random initial pose
  (drawn like a trial's) and scanned with the scene's depth cameras
  (:mod:`simassembly.sim.perception`), the arm at home — what a policy sees at test.

Each sample stores the world-frame clouds and the ground truth ``M_X =
T_canonical_observed`` (4x4) per object, plus its symmetry (continuous axis or
zeros, and up to 8 discrete rotations). Written to ``<out>/<task>_<split>.npz``;
training reads these files. Rotations are applied here once; training adds
fresh random rotations on top (free for the equivariant net, needed by the
non-equivariant ablations).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from .errors import SimAssemblyError
from .eval.datasets import DEFAULT_DIR, build_dataset, dataset_path
from .tasks import get_task


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m simassembly.dataset", description="Write a pose-learning dataset (npz).")
    p.add_argument("--task", required=True)
    p.add_argument("--split", default="train")
    p.add_argument("--shapes", type=int, default=200, help="number of shape seeds (from the split's start)")
    p.add_argument("--points", type=int, default=1024)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=DEFAULT_DIR)
    a = p.parse_args(argv)
    try:
        if a.shapes < 1 or a.points < 16:
            raise SimAssemblyError(f"--shapes {a.shapes} / --points {a.points}: need >= 1 shape and >= 16 points")
        task = get_task(a.task)
        t0 = time.perf_counter()
        data = build_dataset(task, a.split, a.shapes, a.points, a.seed)
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    path = dataset_path(a.out, task.name, a.split)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **data)
    tmp.replace(path)
    print(f"wrote {path}: {len(data['shape_seed'])} samples in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
