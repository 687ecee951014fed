"""The success-rate gate for CI: rerun fixed-seed trials and compare with a checked-in baseline.

    python -m simassembly.regress [--policies oracle] [--task cup,plug] [--baseline PATH] [--workers 2] [--out PATH]

The baseline (default ``simassembly/data/success_baseline.json``) holds, per policy
and task, the seed range and the success count it reached::

    {"tolerance": 1,
     "oracle": {"cup": {"seed": 0, "trials": 10, "successes": 10}, ...},
     "noisy-5mm": {"policy": "noisy-oracle", "options": {"pose_noise": "5,3"}, "cup": {...}},
     "mine": {"policy": "my_pkg.policy:make", "options": {"checkpoint": "w.pt"}, "cup": {...}},
     "twobytwo-realistic": {"policy": "twobytwo", "sensor": "realistic", "cup": {...}}}

A top-level key is the row's label and, unless its entry gives ``"policy"``, its policy spec (any spec
``run --policy`` takes: a built-in, a plugin, ``package.module:Factory``, ``remote://HOST:PORT``);
``"options"`` are its ``--policy-opt`` options and ``"sensor"`` its depth cameras' model (``run --sensor``,
default the shared one of ``eval/spec.py``, ``realistic``). Each row is a run spec, and its trials run through
the batch runner (``eval/batch.py``) on one pool with every other row's.

A task fails the gate when its successes now fall below the baseline's by more
than the tolerance (top level, or an entry's own ``"tolerance"``). Prints a table
(task, policy, seeds, baseline, now, delta, verdict) and the failed seeds; exit 0
when every row passes, 1 when one fails, 2 on bad input. All trials of all rows
share one pool of ``--workers`` processes (run.py's machinery). ``--update``
writes the measured counts back into the baseline file.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path

from .cli import add_out_argument, add_task_argument, tasks_of
from .data import success_baseline
from .errors import ConfigError, InfrastructureError, SimAssemblyError, UnknownNameError
from .eval.backends import add_backend_arguments, check_backend, open_pool
from .eval.batch import Batch, run_batches
from .eval.results import INFRASTRUCTURE_FAILURES
from .eval.runner import WorkerDiedError
from .eval.spec import RunSpec
from .eval.trial import TrialResult
from .outputs import check_output_file, write_json_atomic
from .policies import check_policy_spec, make_policy, options_tuple
from .sim.renderer import check_gl_env, check_renderer
from .sim.sensor import DEFAULT_SENSOR, sensor_names
from .tasks import get_task, is_task_path, known_task_names

DEFAULT_BASELINE = success_baseline()
_TOP_KEYS = ("tolerance", "comment")
_POLICY_KEYS = ("policy", "options", "sensor", "comment")


@dataclass
class GateRow:
    """One (policy, task) line of the gate: its label, what it runs (a run spec) and its baseline."""

    policy: str  # the row's label (the baseline's key)
    spec: RunSpec  # the task, policy spec (the label unless the entry names one), options, sensor and seeds
    baseline: int  # successes in the baseline
    tolerance: int
    results: list[TrialResult] = field(default_factory=list)

    @property
    def task(self) -> str:
        return self.spec.task

    @property
    def seed(self) -> int:
        return self.spec.seed

    @property
    def trials(self) -> int:
        return self.spec.trials

    @property
    def now(self) -> int:
        return sum(r.success for r in self.results)

    @property
    def verdict(self) -> str:
        if len(self.results) < self.trials:
            return "INCOMPLETE"
        if any(r.failure in INFRASTRUCTURE_FAILURES for r in self.results):
            return "POLICY_ERROR"  # not a result: the gate fails, but says it was not the robot
        if self.now < self.baseline - self.tolerance:
            return "FAIL"
        return "better" if self.now > self.baseline else "ok"


def _int(value: object, where: str, lo: int, hi: int | None = None) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < lo or (hi is not None and value > hi):
        rng = f"{lo}..{hi}" if hi is not None else f">= {lo}"
        raise ConfigError(f"{where} = {value!r}: expected an integer {rng}")
    return value


def load_baseline(path: Path, policies: list[str] | None = None, tasks: list[str] | None = None) -> list[GateRow]:
    """The gate rows of ``path``, filtered to ``policies``/``tasks``; every problem names the file and key."""
    try:
        raw = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"--baseline {str(path)!r}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"--baseline {str(path)!r}: not readable JSON ({exc})") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a JSON object of policy -> task -> entry")
    tol = _int(raw.get("tolerance", 0), f"{path}: tolerance", 0)
    known_tasks = known_task_names()
    in_file = [k for k in raw if k not in _TOP_KEYS]
    for name in in_file:
        spec = raw[name].get("policy", name) if isinstance(raw[name], dict) else name
        try:
            check_policy_spec(spec, where=f"{path}: {name}")
        except ConfigError as exc:
            raise ConfigError(f"{exc} (top-level keys besides policies: {', '.join(_TOP_KEYS)})") from None
    for name in policies or []:
        if name not in in_file:
            raise UnknownNameError(f"policy in baseline {path.name}", name, in_file)
    rows: list[GateRow] = []
    for pol in policies or in_file:
        entry = raw[pol]
        if not isinstance(entry, dict):
            raise ConfigError(f"{path}: {pol}: expected an object of task -> entry")
        opts = entry.get("options", {})
        if not isinstance(opts, dict) or not all(isinstance(v, (str, int, float)) and not isinstance(v, bool) for v in opts.values()):
            raise ConfigError(f"{path}: {pol}.options = {opts!r}: expected an object of option -> value")
        options = options_tuple(opts)
        spec = str(entry.get("policy", pol))
        sensor = entry.get("sensor", DEFAULT_SENSOR)
        if sensor not in sensor_names():
            raise UnknownNameError(f"sensor in {path.name} ({pol})", sensor, sensor_names())
        pol_tasks = [k for k in entry if k not in _POLICY_KEYS]
        for t in pol_tasks:
            if t not in known_tasks:
                raise UnknownNameError(f"task in {path.name} ({pol})", t, known_tasks)
        for t in tasks or []:
            if t not in known_tasks:
                raise UnknownNameError("task", t, known_tasks)
        for t in tasks or pol_tasks:
            if t not in pol_tasks:
                raise ConfigError(f"{path}: no baseline for task {t!r} under policy {pol!r}; "
                                  f"it has: {', '.join(pol_tasks)} (run with --update to add it)")
            e, where = entry[t], f"{path}: {pol}.{t}"
            if not isinstance(e, dict) or set(e) - {"seed", "trials", "successes", "tolerance"}:
                raise ConfigError(f"{where} = {e!r}: expected {{seed, trials, successes[, tolerance]}}")
            n = _int(e.get("trials"), f"{where}.trials", 1)
            run = RunSpec(task=t, policy=spec, policy_options=options, sensor=sensor, trials=n,
                          seed=_int(e.get("seed", 0), f"{where}.seed", 0))
            rows.append(GateRow(policy=pol, spec=run, baseline=_int(e.get("successes"), f"{where}.successes", 0, n),
                                tolerance=_int(e.get("tolerance", tol), f"{where}.tolerance", 0)))
    return rows


def run_gate(rows: list[GateRow], workers: int | None, progress: bool = True, backend: str = "local",
             address: str | None = None) -> None:
    """Run every row's trials in one pool of ``backend`` (the batch runner, nothing stored); fills
    ``row.results`` in seed order."""
    specs = {row.task: get_task(row.task) for row in rows}  # a malformed task file fails before the pool starts
    for run in {row.spec for row in rows}:  # so do a bad policy, option, checkpoint
        make_policy(run.policy, task=run.task, options=run.policy_options).close()
    batches = [Batch(specs[row.task], row.spec, label=row.policy) for row in rows]
    with closing(open_pool(backend, workers, address)) as pool:
        run_batches(batches, pool, progress="regress" if progress else None)
    for row, batch in zip(rows, batches, strict=True):
        row.results = sorted(batch.results.values(), key=lambda r: r.seed)


def detectable_drop(baseline: int, trials: int, tolerance: int, power: float = 0.95) -> float:
    """The smallest drop of the true success rate below ``baseline / trials`` [fraction] that fails the gate
    with probability ``power``: the gate fails when successes < baseline - tolerance, so a true rate p fails
    it with probability ``binom.cdf(baseline - tolerance - 1, trials, p)``. 1.0 when no drop can fail it."""
    from scipy.stats import binom

    threshold = baseline - tolerance - 1  # the most successes that still fail the gate
    if threshold < 0:
        return 1.0
    p0 = baseline / trials
    for i in range(1, 1001):  # 0.1-point steps are finer than any gate needs
        p = p0 - i * p0 / 1000
        if binom.cdf(threshold, trials, p) >= power:
            return p0 - p
    return 1.0


def format_gate(rows: list[GateRow]) -> str:
    head = (f"{'task':<8} {'policy':<19} {'sensor':<10} {'seeds':<9} {'baseline':>8} {'now':>6} {'delta':>5} {'tol':>3} "
            f"{'detects':>8}  verdict")
    lines = [head, "-" * len(head)]
    for r in rows:
        seeds = f"{r.seed}..{r.seed + r.trials - 1}"
        drop = detectable_drop(r.baseline, r.trials, r.tolerance)
        lines.append(f"{r.task:<8} {r.policy:<19} {r.spec.sensor:<10} {seeds:<9} {f'{r.baseline}/{r.trials}':>8} {f'{r.now}/{r.trials}':>6} "
                     f"{r.now - r.baseline:>+5d} {r.tolerance:>3} {f'-{100 * drop:.0f} pt':>8}  {r.verdict}")
    lines.append("detects: the smallest drop of the true success rate that this row's trials catch with 95% probability")
    for r in rows:
        bad = [x for x in r.results if not x.success]
        if bad:
            lines.append(f"  {r.task}/{r.policy} failed seeds: " + ", ".join(f"{x.seed} ({x.failure})" for x in bad))
    return "\n".join(lines)


def update_baseline(path: Path, rows: list[GateRow]) -> None:
    raw = json.loads(path.read_text()) if path.is_file() else {"tolerance": 1}
    for r in rows:
        raw.setdefault(r.policy, {})
        raw[r.policy][r.task] = {"seed": r.seed, "trials": r.trials, "successes": r.now}
    write_json_atomic(path, raw)


def _names(text: str | None) -> list[str] | None:
    return [s for s in (x.strip() for x in text.split(",")) if s] if text else None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m simassembly.regress", description="Success-rate gate against a baseline.")
    p.add_argument("--baseline", type=Path, default=DEFAULT_BASELINE, help=f"baseline JSON [{DEFAULT_BASELINE.name}]")
    p.add_argument("--policies", default=None, help="comma-separated policies [all in the baseline]")
    add_task_argument(p, "tasks to gate [all in the baseline]")
    add_backend_arguments(p, default_workers=2)
    add_out_argument(p, "also write the gate's rows and trials here", old=("--json",), type=Path, default=None)
    p.add_argument("--update", action="store_true", help="write the measured successes into the baseline file")
    a = p.parse_args(argv)
    try:
        check_backend(a.backend, a.workers, a.address)
        tasks = tasks_of(a) or None
        if tasks is not None:  # a task file by path counts by its name, which the baseline's entries use
            tasks = [get_task(t).name if is_task_path(t) else t for t in tasks]
        rows = load_baseline(a.baseline, _names(a.policies), tasks)
        if not rows:
            raise ConfigError(f"{a.baseline}: no (policy, task) entries to run")
        # outputs and the renderer are checked before the gate runs, so a pass is never followed by a crash
        json_path = check_output_file(a.out, "--out") if a.out else None
        if a.update:
            check_output_file(a.baseline, "--update (the baseline file)")
        check_gl_env(rendering=False)
        if any(r.spec.policy not in ("oracle", "noisy-oracle") for r in rows):
            check_renderer()
        t0 = time.perf_counter()
        run_gate(rows, a.workers, backend=a.backend, address=a.address)
    except (WorkerDiedError, InfrastructureError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted", file=sys.stderr)
        return 130
    print(format_gate(rows))
    failed = [r for r in rows if r.verdict in ("FAIL", "INCOMPLETE", "POLICY_ERROR")]
    n = sum(r.trials for r in rows)
    print(f"\n{len(rows) - len(failed)}/{len(rows)} rows pass, {n} trials in {time.perf_counter() - t0:.0f} s "
          f"({a.workers or 'all'} workers{', on Ray' if a.backend == 'ray' else ''}): {'FAILED' if failed else 'passed'}")
    if json_path is not None:
        write_json_atomic(json_path, {"baseline": str(a.baseline), "passed": not failed, "rows": [
            {"task": r.task, "policy": r.policy, "sensor": r.spec.sensor, "seed": r.seed, "trials": r.trials, "baseline": r.baseline,
             "now": r.now, "tolerance": r.tolerance, "verdict": r.verdict, "trials_detail": [x.to_json() for x in r.results]}
            for r in rows]})
    if a.update:
        update_baseline(a.baseline, rows)
        print(f"updated {a.baseline}")
        return 0
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
