"""Pose benchmark on held-out test shapes: RMSE(T), MAE(T), RMSE(R), median geodesic, Chamfer — markdown.

    python -m simassembly.bench_pose --task bread --policy twobytwo [--shapes 20] [--data data/]

Uses ``<data>/<task>_test.npz`` (built here from the task's *test* shape seeds
when missing: full surface clouds at random poses and camera clouds from a
trial scene; ``--sensor NAME`` scans them with that depth-sensor model, cached
as ``<task>_test_<sensor>.npz``). Prints one table per cloud kind (full,
camera) with a row per object (A, B) and their mean, plus the policy's median
inference time per pair.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import SimAssemblyError
from .eval.datasets import DEFAULT_DIR
from .eval.pose_benchmark import benchmark
from .policies import POLICY_NAMES
from .sim.sensor import sensor_names


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m simassembly.bench_pose", description=__doc__.split("\n")[0])
    p.add_argument("--task", required=True, help="the task (one)")
    p.add_argument("--policy", default="twobytwo", help=f"one of: {', '.join(POLICY_NAMES)}")
    p.add_argument("--checkpoint", default=None, help="the model file [the policy's checkpoint for the task]")
    p.add_argument("--shapes", type=int, default=20, help="held-out test shapes measured [20]")
    p.add_argument("--data", type=Path, default=DEFAULT_DIR, help=f"folder of the test datasets (built there when missing) [{DEFAULT_DIR}]")
    p.add_argument("--card", type=Path, default=None, help="append the table to this model card")
    p.add_argument("--sensor", default="ideal", help=f"the camera clouds' depth-sensor model, one of {', '.join(sensor_names())} [ideal]")
    p.add_argument("--sensor-noise-scale", type=float, default=1.0, metavar="K", help="factor on the sensor's noise, >= 0 [1]")
    a = p.parse_args(argv)
    if "," in a.task:  # one task per command: its dataset and table are the task's
        p.error(f"--task {a.task!r}: takes one task; run the command once per task")
    try:
        if a.shapes < 1:
            raise SimAssemblyError(f"--shapes {a.shapes}: must be >= 1")
        table = benchmark(a.task, a.policy, a.shapes, a.data, a.checkpoint, a.sensor, a.sensor_noise_scale)
        print(table)
        if a.card:
            with open(a.card, "a") as f:
                f.write("\n" + table.replace("## Pose", "## Test-shape pose") + "\n")
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
