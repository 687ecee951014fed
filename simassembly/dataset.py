"""Build pose-learning data for a task: the command line of :mod:`simassembly.eval.datasets`.

    python -m simassembly.dataset --task bread --split train --shapes 200 [--out data/]
        [--sensor NAME [--sensor-noise-scale K] [--sensor-randomise LO,HI]] [--scans K]
    python -m simassembly.dataset --task bread --format bop --split test --shapes 20 --out bop/ [--image-size 640x480]

``--format bop`` writes the BOP layout instead (``eval/bop.py``: models, scenes, depth, masks, ground truth) under
``<out>/<task>/``, for 6D pose estimators that read BOP datasets.

Full surface clouds at random poses and camera clouds from trial scenes, with ground-truth ``M_X``
and symmetries, written to ``<out>/<task>_<split>.npz`` (train shapes only for training; the format
is documented in the library module). The camera clouds are scanned with the ``--sensor`` preset (default
``ideal``), its noise times K, and with ``--sensor-randomise LO,HI`` each sample's noise magnitudes scaled
again by factors drawn from [LO, HI] (``sim/sensor.py``). ``--scans K`` gives each shape K samples,
each a fresh pose, scene and noise draw.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from .cli import add_fresh_argument
from .errors import ConfigError, SimAssemblyError, UnknownNameError
from .eval.bop import write_bop
from .eval.datasets import DEFAULT_DIR, build_dataset, dataset_path
from .outputs import check_output_dir, check_output_file, replace_atomically
from .sim.renderer import check_gl_env, check_renderer
from .sim.sensor import get_sensor, sensor_names
from .sim.video import parse_video_size
from .tasks import get_task

SPLITS = ("train", "test")
FORMATS = ("npz", "bop")


def parse_randomise(text: str) -> tuple[float, float]:
    """``"LO,HI"`` -> (lo, hi) with 0 <= lo <= hi, finite; ConfigError names the flag."""
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError:
        raise ConfigError(f"--sensor-randomise {text!r}: expected LO,HI, two numbers, e.g. 0.5,1.5") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
        raise ConfigError(f"--sensor-randomise {text!r}: needs 0 <= LO <= HI, both finite")
    return lo, hi


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m simassembly.dataset", description="Write a pose-learning dataset (npz).")
    p.add_argument("--task", required=True, help="the task (one)")
    p.add_argument("--split", default="train", help=f"shape seeds to use, one of {', '.join(SPLITS)} [train]")
    p.add_argument("--shapes", type=int, default=200, help="number of shape seeds (from the split's start)")
    p.add_argument("--points", type=int, default=1024, help="points per cloud, >= 16 [1024]")
    p.add_argument("--seed", type=int, default=0, help="seed of the random poses, >= 0 [0]")
    p.add_argument("--out", type=Path, default=DEFAULT_DIR, help="folder of the datasets (may hold others) [data]")
    p.add_argument("--sensor", default="ideal", help=f"the depth cameras' model, one of {', '.join(sensor_names())} [ideal]")
    p.add_argument("--sensor-noise-scale", type=float, default=1.0, metavar="K", help="factor on the sensor's noise, >= 0 [1]")
    p.add_argument("--scans", type=int, default=1, metavar="K",
                   help="samples per shape, each a fresh pose, scene and sensor noise draw, >= 1 [1]")
    p.add_argument("--format", default="npz", help=f"one of {', '.join(FORMATS)}: the learning data, or the BOP layout [npz]")
    p.add_argument("--image-size", default=None, metavar="WxH", help="--format bop: the images' size in pixels [640x480]")
    add_fresh_argument(p, "--format bop: write into a non-empty <out>/<task>/ anyway (files of the same name are replaced)")
    p.add_argument("--sensor-randomise", default=None, metavar="LO,HI",
                   help="per sample, scale each noise magnitude again by a factor drawn from [LO, HI] [off]")
    a = p.parse_args(argv)
    if "," in a.task:  # one task per command: its output is named by it
        p.error(f"--task {a.task!r}: takes one task; run the command once per task")
    try:
        # every check before the first shape is generated: a bad flag or folder costs nothing
        if a.shapes < 1 or a.points < 16:
            raise ConfigError(f"--shapes {a.shapes} / --points {a.points}: need >= 1 shape and >= 16 points")
        if a.seed < 0:
            raise ConfigError(f"--seed {a.seed}: must be an integer >= 0")
        if a.scans < 1:
            raise ConfigError(f"--scans {a.scans}: must be an integer >= 1")
        if a.split not in SPLITS:
            raise UnknownNameError("split", a.split, SPLITS)
        if a.format not in FORMATS:
            raise UnknownNameError("--format", a.format, FORMATS)
        if a.format != "bop" and (a.image_size is not None or a.fresh):
            raise ConfigError(f"--image-size / --fresh apply to --format bop only (--format {a.format} writes no images)")
        image_size = parse_video_size(a.image_size or "640x480", "--image-size") if a.format == "bop" else None
        randomise = parse_randomise(a.sensor_randomise) if a.sensor_randomise is not None else None
        get_sensor(a.sensor, a.sensor_noise_scale)  # an unknown name or a bad scale: exit 2 now
        check_gl_env()  # a bad MUJOCO_GL value costs nothing to find; the renderer itself is started below
        task = get_task(a.task)
        n_split = len(task.train_seeds if a.split == "train" else task.test_seeds)
        if a.shapes > n_split:
            raise ConfigError(f"--shapes {a.shapes}: the {task.name} {a.split} split has only {n_split} shape seeds")
        if a.format == "bop":
            if randomise is not None or a.scans != 1 or a.points != 1024:
                raise ConfigError("--sensor-randomise / --scans / --points apply to --format npz only")
            check_output_dir(a.out / task.name, "--out", force=a.fresh)
            check_renderer()
            t0 = time.perf_counter()
            width, height = image_size
            root = write_bop(task, a.split, a.shapes, a.out, a.sensor, a.sensor_noise_scale, a.seed, width, height)
            print(f"wrote {root}: {a.shapes} scenes of {a.split} in {time.perf_counter() - t0:.0f} s")
            return 0
        check_output_dir(a.out, "--out", force=True)
        path = check_output_file(dataset_path(a.out, task.name, a.split), "--out")  # resolved through a symlink
        check_renderer()  # the camera clouds need the offscreen renderer: fail now, not after the first shape
        t0 = time.perf_counter()
        data = build_dataset(task, a.split, a.shapes, a.points, a.seed, sensor=a.sensor,
                             sensor_noise_scale=a.sensor_noise_scale, sensor_randomise=randomise,
                             scans_per_shape=a.scans)
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        replace_atomically(path, lambda f: np.savez_compressed(f, **data), binary=True)
    except OSError as exc:  # a disk fault after the work: say so, leave no half-written file
        print(f"error: cannot write {path}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(f"wrote {path}: {len(data['shape_seed'])} samples in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
