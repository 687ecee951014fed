"""Point accuracy of the simulated scan per depth-sensor model: the command line of :mod:`simassembly.eval.scan_accuracy`.

    python -m simassembly.bench_scan_accuracy [--task T[,T...] ...] [--sensor NAME ...] [--sensor-noise-scale K]
        [--seeds N] [--seed S] [--unfiltered]

For each task (default: all) and sensor preset (default: all), the scenes of trial seeds S..S+N-1 at their
initial pose are scanned as trials scan them, and the distances of the resampled clouds' points to the true
surfaces are printed as a markdown table (median and 95th percentile [mm] for A and B, the largest, and the
raw points per scan). ``--unfiltered`` adds each real sensor once more without its depth filter, to show what
the filter removes. Bad input exits 2.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace

from .cli import add_task_argument, tasks_of
from .errors import ConfigError, SimAssemblyError
from .eval.scan_accuracy import format_accuracy_table, scan_accuracy
from .sim.renderer import check_gl_env, check_renderer
from .sim.sensor import DepthFilter, get_sensor, noisy_sensor_names, sensor_names
from .tasks import get_task, task_choices, task_names


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m simassembly.bench_scan_accuracy",
                                description="Distance of scanned points to the true surfaces, per sensor model.")
    add_task_argument(p, f"tasks, each one of {task_choices()}, or PATH.toml [all]")
    p.add_argument("--sensor", action="append", default=None, help=f"repeatable; one of {', '.join(sensor_names())} [all]")
    p.add_argument("--sensor-noise-scale", type=float, default=1.0, metavar="K", help="factor on every sensor's noise [1]")
    p.add_argument("--seeds", type=int, default=10, help="trial seeds per task, >= 1 [10]")
    p.add_argument("--seed", type=int, default=0, help="first trial seed, >= 0 [0]")
    p.add_argument("--unfiltered", action="store_true", help="also each real sensor without its depth filter")
    a = p.parse_args(argv)
    try:
        if a.seeds < 1 or a.seed < 0:
            raise ConfigError(f"--seeds {a.seeds} / --seed {a.seed}: need >= 1 seed from a seed >= 0")
        k = a.sensor_noise_scale
        if not (math.isfinite(k) and k >= 0):
            raise ConfigError(f"--sensor-noise-scale {k}: must be a finite number >= 0")
        sensors = {}
        for name in a.sensor or sensor_names():
            # every preset by default: the one without noise is the exact render at any scale, so it stays unscaled
            scale = k if a.sensor or name in noisy_sensor_names() else 1.0
            model = get_sensor(name, scale)
            label = name if scale == 1 else f"{name} x{scale:g}"
            sensors[label] = model
            if a.unfiltered and not model.depth_filter.is_off:
                sensors[f"{label} (no filter)"] = replace(model, depth_filter=DepthFilter())
        tasks = [get_task(t) for t in (tasks_of(a) or task_names())]
        check_gl_env()
        check_renderer()
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows = [row for task in tasks for row in scan_accuracy(task, sensors, range(a.seed, a.seed + a.seeds))]
    print(format_accuracy_table(rows))
    print(f"\n{a.seeds} seeds from {a.seed} per task, {len(sensors)} sensors, {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
