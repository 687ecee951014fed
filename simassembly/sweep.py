"""Tolerance curves: success of each task against a controlled pose error (docs/guides/evaluation.md, "Tolerance curves").

    python -m simassembly.sweep --task T[,T2...] --pose-noise 0,2,5,10,20 [--rotation-noise 0,2,5,10,20]
        --trials N [--seed S] [--workers K] [--backend ray [--address HOST:PORT]] [--out DIR] [--data DIR]
        [--shapes 20] [--fresh]

``--pose-noise`` gives translation levels [mm] (rotation 0), ``--rotation-noise`` rotation levels [deg]
(translation 0); either or both, and level 0 (no error) is run once and anchors both curves. Each level
runs N trials with seeds S..S+N-1 of the ``noisy-oracle`` with the error on B's estimate, so that A's
placement relative to B is off by exactly the level (``eval/sweep.py``). DIR (default results/tolerance)
gets ``<task>.csv``, ``<task>.png``, ``<task>.json`` (the trials) and ``summary.md``: the 50% points and the
learned ``twobytwo`` policy's comparable errors, from the pose benchmark's test data in ``--data``.

A sensor-noise curve instead (docs/guides/evaluation.md, "Sensor-noise curves"; ``eval/sensor_sweep.py``):

    python -m simassembly.sweep --task T[,T2...] --sensor-noise 0,0.5,1,2 [--sensor realistic]
        [--policy twobytwo] [--policy-opt KEY=VALUE ...] [--checkpoint-dir DIR] [--outline-refinement on|off]
        --trials N [--seed S] [--workers K] [--backend ray [--address HOST:PORT]] [--out DIR] [--fresh]

runs N trials of the policy at every noise scale K of the sensor preset (K = 0: the ideal render) and
writes the same four kinds of file into DIR (default results/sensor_noise). ``--checkpoint-dir DIR``
reads a learned policy's checkpoints from DIR/<task>.pt (e.g. a retrained set: a folder, as a sweep has one
checkpoint per task); the store is keyed by the checkpoint's fingerprint, so another model's trials are never
reused. The two kinds of sweep do not mix:
``--sensor-noise`` with ``--pose-noise`` or ``--rotation-noise`` is an error.

The run options (``--policy``, ``--policy-opt``, ``--sensor``, ``--outline-refinement``, ``--seed``, ``--trials``) are
the run spec's flags (``eval/spec.py``). Each task's trials are a trial store (``eval/store.py``) keyed by the run's
identity, run by the batch runner (``eval/batch.py``): every finished trial is stored at once and every finished
level rewrites the CSV and plot (atomically), so an interrupted sweep keeps what finished and the same command
continues it; a store of another identity is refused, and ``--fresh`` discards the stored trials of the named tasks.
Stores written before this format (schema 1, a ``key`` beside the trials) are read through each sweep's migration.
Bad input exits 2 before any trial, a machine fault 1, Ctrl-C 130.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .cli import add_fresh_argument, add_out_argument, add_task_argument, tasks_of
from .errors import ConfigError, InfrastructureError, SimAssemblyError
from .eval import sensor_sweep
from .eval import sweep as tolerance
from .eval.backends import add_backend_arguments
from .eval.runner import WorkerDiedError
from .eval.sensor_sweep import SensorSweepConfig
from .eval.spec import RunSpec, add_spec_arguments
from .eval.sweep import DEFAULT_OUT, UNITS, SweepConfig, crossing, learned_relative_errors, parse_levels, task_rows
from .outputs import check_output_dir
from .policies import parse_policy_options
from .sim.renderer import check_gl_env, check_renderer
from .tasks import get_task, is_task_path

EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED = 2, 1, 130
SENSOR_ONLY = ("policy", "policy_options", "sensor", "outline_refinement")  # spec fields of the sensor-noise curve alone


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m simassembly.sweep", description=__doc__.split("\n")[0])
    add_task_argument(p, "the tasks: a name, or PATH.toml, a task file")
    p.add_argument("--pose-noise", default=None, metavar="MM,...", help="translation error levels [mm], e.g. 0,2,5,10,20")
    p.add_argument("--rotation-noise", default=None, metavar="DEG,...", help="rotation error levels [deg], e.g. 2,5,10,20")
    p.add_argument("--sensor-noise", default=None, metavar="K,...",
                   help="a sensor-noise curve instead: noise scales of --sensor, e.g. 0,0.5,1,2 (0: the ideal render)")
    add_spec_arguments(p, skip=("sensor_noise_scale", "split"))  # the levels are the scale; a sweep runs the test shapes
    p.add_argument("--checkpoint-dir", type=Path, default=None, metavar="DIR",
                   help="--sensor-noise, learned policy: read DIR/<task>.pt instead of the shipped checkpoints")
    add_backend_arguments(p, default_workers=1)
    add_out_argument(p, f"output folder [{DEFAULT_OUT}; with --sensor-noise {sensor_sweep.DEFAULT_OUT}]", type=Path, default=None)
    p.add_argument("--data", type=Path, default=None, help="pose-benchmark test data, built when missing [data]")
    p.add_argument("--shapes", type=int, default=None, help="test shapes for the learned policy's errors [20]")
    add_fresh_argument(p, "discard the trials stored in --out for these tasks")
    return p


def _given(a: argparse.Namespace, name: str) -> object:
    return getattr(a, f"spec_{name}", None)


def _sensor_config(a: argparse.Namespace) -> SensorSweepConfig:
    other = [f for f, v in (("--pose-noise", a.pose_noise), ("--rotation-noise", a.rotation_noise), ("--data", a.data),
                            ("--shapes", a.shapes)) if v is not None]
    if other:
        raise ConfigError(f"--sensor-noise with {other[0]}: a sweep has one axis; run the tolerance curve "
                          "(--pose-noise/--rotation-noise, with --data/--shapes) as its own command")
    refine = _given(a, "outline_refinement")
    return SensorSweepConfig(
        tasks=tuple(a.tasks), scales=parse_levels(a.sensor_noise, "--sensor-noise", unit=sensor_sweep.SCALE_UNIT),
        policy=_given(a, "policy") or sensor_sweep.DEFAULT_POLICY, policy_options=parse_policy_options(_given(a, "policy_options") or []),
        checkpoint_dir=a.checkpoint_dir, sensor=_given(a, "sensor") or sensor_sweep.DEFAULT_SENSOR,
        outline_refinement=True if refine is None else refine, trials=a.trials, seed=a.seed, workers=a.workers,
        backend=a.backend, address=a.address, out=a.out or sensor_sweep.DEFAULT_OUT)


def parse_args(argv: list[str] | None) -> tuple[SweepConfig | SensorSweepConfig, bool]:
    """argv -> the validated sweep config (a tolerance or a sensor-noise sweep) and ``--fresh``; ConfigError names
    any bad value, and a flag of the other kind of sweep."""
    p = _parser()
    a = p.parse_args(argv)
    if _given(a, "trials") is None:
        p.error("the following arguments are required: --trials")
    a.trials, a.seed = _given(a, "trials"), RunSpec.seed if _given(a, "seed") is None else _given(a, "seed")
    a.tasks = [get_task(t).name if is_task_path(t) else t for t in tasks_of(a)]  # a task file's store is <out>/<its name>.json
    if a.sensor_noise is not None:
        return _sensor_config(a), a.fresh
    other = [f for f, v in (*((f"--{n.replace('_', '-')}", _given(a, n)) for n in SENSOR_ONLY),
                            ("--checkpoint-dir", a.checkpoint_dir)) if v is not None]
    if other:
        other = ["--policy-opt" if o == "--policy-options" else o for o in other]
        raise ConfigError(f"{other[0]}: only with --sensor-noise (the tolerance curve always runs the noisy-oracle "
                          "on the exact render)")
    cfg = SweepConfig(tasks=tuple(a.tasks),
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
        lib = sensor_sweep if isinstance(cfg, SensorSweepConfig) else tolerance
        states = lib.prepare(cfg, fresh)  # every policy built and every store read (and locked) before any trial
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return _run(cfg, states)
    finally:
        tolerance.close(states)


def _run(cfg: SweepConfig | SensorSweepConfig, states: dict) -> int:
    """The sweep's missing trials, then a line per task; the exit code (finished trials are kept either way)."""
    try:
        if isinstance(cfg, SensorSweepConfig):
            t0 = time.perf_counter()
            todo = sensor_sweep.run_sensor_sweep(cfg, states, progress="sensor sweep")
        else:
            _learned_errors(cfg, states)
            t0 = time.perf_counter()
            todo = tolerance.run_sweep(cfg, states, progress="sweep")
    except (WorkerDiedError, InfrastructureError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"\ninterrupted: finished trials are kept in {cfg.out}; the same command continues", file=sys.stderr)
        return EXIT_INTERRUPTED
    for line in _task_lines(cfg, states):
        print(line)
    where = f"{cfg.workers or 'all'} workers" + (", on Ray" if cfg.backend == "ray" else "")
    print(f"{todo} trials in {time.perf_counter() - t0:.0f} s ({where}); wrote {cfg.out}/summary.md")
    return 0


def _learned_errors(cfg: SweepConfig, states: dict) -> None:
    for name, s in states.items():
        s.learned = learned_relative_errors(name, cfg.shapes, cfg.data_dir)
        shown = (f"median {s.learned.median('translation'):.1f} mm / {s.learned.median('rotation'):.1f} deg"
                 if s.learned.available else s.learned.note)
        print(f"{name}: {s.learned.policy} A-in-B placement error {shown}", file=sys.stderr)


def _task_lines(cfg: SweepConfig | SensorSweepConfig, states: dict) -> list[str]:
    out = []
    for name, s in states.items():
        if isinstance(cfg, SensorSweepConfig):
            rows = sensor_sweep.task_rows(cfg, name, s.records)
            cells = ", ".join(f"K={r.scale:g} {r.successes}/{r.n}" for r in rows)
            out.append(f"{name}: {cells}; success < 50% from {sensor_sweep.half_success_scale(rows) if rows else 'no level'}")
        else:
            rows = task_rows(cfg, name, s.records)
            points = ", ".join(f"{axis} {crossing(rows, axis).text(UNITS[axis], [r.level for r in rows if r.axis == axis])}"
                               for axis in UNITS if cfg.axis_levels(axis))
            out.append(f"{name}: 50% point {points}")
    return out


if __name__ == "__main__":
    sys.exit(main())
