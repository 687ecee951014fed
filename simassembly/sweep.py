"""Tolerance curves: success of each task against a controlled pose error (docs/guides/evaluation.md, "Tolerance curves").

    python -m simassembly.sweep --task T [--task T2 ...] --pose-noise 0,2,5,10,20 [--rotation-noise 0,2,5,10,20]
        --trials N [--seed S] [--workers K] [--out DIR] [--data DIR] [--shapes 20] [--fresh]

``--pose-noise`` gives translation levels [mm] (rotation 0), ``--rotation-noise`` rotation levels [deg]
(translation 0); either or both, and level 0 (no error) is run once and anchors both curves. Each level
runs N trials with seeds S..S+N-1 of the ``noisy-oracle`` with the error on B's estimate, so that A's
placement relative to B is off by exactly the level (``eval/sweep.py``). DIR (default results/tolerance)
gets ``<task>.csv``, ``<task>.png``, ``<task>.json`` (the trials) and ``summary.md``: the 50% points and the
learned ``twobytwo`` policy's comparable errors, from the pose benchmark's test data in ``--data``.

A sensor-noise curve instead (docs/guides/evaluation.md, "Sensor-noise curves"; ``eval/sensor_sweep.py``):

    python -m simassembly.sweep --task T [--task T2 ...] --sensor-noise 0,0.5,1,2 [--sensor realistic]
        [--policy twobytwo] [--policy-opt KEY=VALUE ...] [--checkpoint-dir DIR] --trials N [--seed S]
        [--workers K] [--out DIR] [--fresh]

runs N trials of the policy at every noise scale K of the sensor preset (K = 0: the ideal render) and
writes the same four kinds of file into DIR (default results/sensor_noise). ``--checkpoint-dir DIR``
reads a learned policy's checkpoints from DIR/<task>.pt (e.g. a retrained set); the store is keyed by the
checkpoint's fingerprint, so another model's trials are never reused. The two kinds of sweep do not mix:
``--sensor-noise`` with ``--pose-noise`` or ``--rotation-noise`` is an error.

Every finished trial is stored at once and every finished level rewrites the CSV and plot (atomically), so
an interrupted sweep keeps what finished and the same command continues it; ``--fresh`` discards the
stored trials of the named tasks. Bad input exits 2 before any trial, a machine fault 1, Ctrl-C 130.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Callable
from pathlib import Path

from .errors import ConfigError, InfrastructureError, SimAssemblyError
from .eval import sensor_sweep
from .eval.backends import add_backend_arguments
from .eval.runner import WorkerDiedError
from .eval.sensor_sweep import SensorSweepConfig
from .eval.sweep import (
    DEFAULT_OUT,
    UNITS,
    SweepConfig,
    crossing,
    learned_relative_errors,
    missing_trials,
    parse_levels,
    prepare,
    run_sweep,
    task_rows,
)
from .outputs import ResultsLock, check_output_dir
from .policies import parse_policy_options
from .sim.renderer import check_gl_env, check_renderer
from .sim.sensor import sensor_names
from .tasks import get_task, is_task_path, task_choices

EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED = 2, 1, 130


def parse_args(argv: list[str] | None) -> tuple[SweepConfig | SensorSweepConfig, bool]:
    """argv -> the validated sweep config (a tolerance or a sensor-noise sweep) and ``--fresh``; ConfigError names
    any bad value, and a flag of the other kind of sweep."""
    p = argparse.ArgumentParser(prog="python -m simassembly.sweep", description=__doc__.split("\n")[0])
    p.add_argument("--task", action="append", default=[], help=f"repeatable; one of: {task_choices()}; or PATH.toml, a task file")
    p.add_argument("--pose-noise", default=None, metavar="MM,...", help="translation error levels [mm], e.g. 0,2,5,10,20")
    p.add_argument("--rotation-noise", default=None, metavar="DEG,...", help="rotation error levels [deg], e.g. 2,5,10,20")
    p.add_argument("--sensor-noise", default=None, metavar="K,...",
                   help="a sensor-noise curve instead: noise scales of --sensor, e.g. 0,0.5,1,2 (0: the ideal render)")
    p.add_argument("--sensor", default=None, help=f"--sensor-noise: the preset to scale, one of {', '.join(sensor_names())} "
                   f"[{sensor_sweep.DEFAULT_SENSOR}]")
    p.add_argument("--policy", default=None, help=f"--sensor-noise: the policy under test [{sensor_sweep.DEFAULT_POLICY}]")
    p.add_argument("--policy-opt", action="append", default=[], metavar="KEY=VALUE", help="--sensor-noise: a policy option")
    p.add_argument("--checkpoint-dir", type=Path, default=None, metavar="DIR",
                   help="--sensor-noise, learned policy: read DIR/<task>.pt instead of the shipped checkpoints")
    p.add_argument("--trials", type=int, required=True, help="trials per level (seeds S..S+N-1 at every level)")
    p.add_argument("--seed", type=int, default=0, help="first seed [0]")
    add_backend_arguments(p, default_workers=1)
    p.add_argument("--out", type=Path, default=None,
                   help=f"output folder [{DEFAULT_OUT}; with --sensor-noise {sensor_sweep.DEFAULT_OUT}]")
    p.add_argument("--data", type=Path, default=None, help="pose-benchmark test data, built when missing [data]")
    p.add_argument("--shapes", type=int, default=None, help="test shapes for the learned policy's errors [20]")
    p.add_argument("--fresh", action="store_true", help="discard the trials stored in --out for these tasks")
    a = p.parse_args(argv)
    a.task = [get_task(t).name if is_task_path(t) else t for t in a.task]  # a task file's store is <out>/<its name>.json
    if a.sensor_noise is not None:
        other = [f for f, v in (("--pose-noise", a.pose_noise), ("--rotation-noise", a.rotation_noise), ("--data", a.data),
                                ("--shapes", a.shapes)) if v is not None]
        if other:
            raise ConfigError(f"--sensor-noise with {other[0]}: a sweep has one axis; run the tolerance curve "
                              "(--pose-noise/--rotation-noise, with --data/--shapes) as its own command")
        cfg: SweepConfig | SensorSweepConfig = SensorSweepConfig(
            tasks=tuple(a.task), scales=parse_levels(a.sensor_noise, "--sensor-noise", unit=sensor_sweep.SCALE_UNIT),
            policy=a.policy or sensor_sweep.DEFAULT_POLICY, policy_options=parse_policy_options(a.policy_opt),
            checkpoint_dir=a.checkpoint_dir, sensor=a.sensor or sensor_sweep.DEFAULT_SENSOR, trials=a.trials, seed=a.seed,
            workers=a.workers, backend=a.backend, address=a.address, out=a.out or sensor_sweep.DEFAULT_OUT)
        return cfg, a.fresh
    other = [f for f, v in (("--sensor", a.sensor), ("--policy", a.policy), ("--policy-opt", a.policy_opt or None),
                            ("--checkpoint-dir", a.checkpoint_dir)) if v is not None]
    if other:
        raise ConfigError(f"{other[0]}: only with --sensor-noise (the tolerance curve always runs the noisy-oracle "
                          "on the exact render)")
    cfg = SweepConfig(tasks=tuple(a.task),
                      translation_mm=parse_levels(a.pose_noise, "--pose-noise") if a.pose_noise is not None else (),
                      rotation_deg=parse_levels(a.rotation_noise, "--rotation-noise") if a.rotation_noise is not None else (),
                      trials=a.trials, seed=a.seed, workers=a.workers, backend=a.backend, address=a.address,
                      out=a.out or DEFAULT_OUT, data_dir=a.data or Path("data"), shapes=20 if a.shapes is None else a.shapes)
    return cfg, a.fresh


def main(argv: list[str] | None = None) -> int:
    try:
        cfg, fresh = parse_args(argv)
        check_output_dir(cfg.out, "--out", force=True)  # the sweep writes only its own file names there
        check_gl_env(rendering=False)
        check_renderer()  # the learned policy's errors (and its trials' scans) need the cameras
        if isinstance(cfg, SensorSweepConfig):  # every policy built and every store read before any trial
            sensor_states = sensor_sweep.prepare(cfg, fresh)
        else:
            states = prepare(cfg, fresh)
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if isinstance(cfg, SensorSweepConfig):
        done = _run_locked(cfg.out, [s.store for s in sensor_states.values()], "sensor sweep", lambda: None,
                           lambda: sensor_sweep.missing_trials(cfg, sensor_states),
                           lambda tick: sensor_sweep.run_sensor_sweep(cfg, sensor_states, on_progress=lambda *_: tick()))
        if isinstance(done, int):
            return done
        for name, s in sensor_states.items():
            rows = sensor_sweep.task_rows(cfg, name, s.records)
            cells = ", ".join(f"K={r.scale:g} {r.successes}/{r.n}" for r in rows)
            print(f"{name}: {cells}; success < 50% from {sensor_sweep.half_success_scale(rows) if rows else 'no level'}")
    else:
        def before_tolerance() -> None:
            for name, s in states.items():
                s.learned = learned_relative_errors(name, cfg.shapes, cfg.data_dir)
                shown = (f"median {s.learned.median('translation'):.1f} mm / {s.learned.median('rotation'):.1f} deg"
                         if s.learned.available else s.learned.note)
                print(f"{name}: {s.learned.policy} A-in-B placement error {shown}", file=sys.stderr)

        done = _run_locked(cfg.out, [s.store for s in states.values()], "sweep", before_tolerance,
                           lambda: missing_trials(cfg, states),
                           lambda tick: run_sweep(cfg, states, on_progress=lambda *_: tick()))
        if isinstance(done, int):
            return done
        for name, s in states.items():
            rows = task_rows(cfg, name, s.records)
            points = ", ".join(f"{axis} {crossing(rows, axis).text(UNITS[axis], [r.level for r in rows if r.axis == axis])}"
                               for axis in UNITS if cfg.axis_levels(axis))
            print(f"{name}: 50% point {points}")
    todo, seconds = done
    where = f"{cfg.workers or 'all'} workers" + (", on Ray" if cfg.backend == "ray" else "")
    print(f"{todo} trials in {seconds:.0f} s ({where}); wrote {cfg.out}/summary.md")
    return 0


def _run_locked(out: Path, stores: list[Path], desc: str, before: Callable[[], None], missing: Callable[[], int],
                run: Callable[[Callable[[], None]], None]) -> int | tuple[int, float]:
    """Either sweep's trials with every store locked: ``before()``, then ``run(tick)`` with a progress bar of
    ``missing()`` trials. Returns (trials run, seconds), or the exit code when it stopped: a dead worker or an
    infrastructure fault, a config error found late, an interrupt (finished trials are kept either way)."""
    bar = None
    try:
        with contextlib.ExitStack() as locks:
            for store in stores:
                locks.enter_context(ResultsLock(store))
            before()
            t0 = time.perf_counter()
            todo = missing()
            from tqdm import tqdm

            bar = tqdm(total=todo, desc=desc, unit="trial", file=sys.stderr)
            run(lambda: bar.update(1))
            bar.close()
    except (WorkerDiedError, InfrastructureError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"\ninterrupted: finished trials are kept in {out}; the same command continues", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        if bar is not None:
            bar.close()
    return todo, time.perf_counter() - t0


if __name__ == "__main__":
    sys.exit(main())
