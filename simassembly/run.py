"""The CLI: N seeded robot trials of one task and policy, a table, the success rate and its lower bound.

    python -m simassembly.run --task bread --trials 10 --policy oracle [--seed S] [--json PATH]

Trial i uses seed S+i (shape ``test_seeds[(S+i) % n_test]``). With ``--json``
the results file is rewritten atomically after every trial, so an interrupted
run keeps what finished. Bad input exits with code 2 and names the valid choices.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

from .errors import SimAssemblyError
from .policies import POLICY_NAMES, make_policy
from .tasks import get_task, task_names
from .trial import SPLITS, TrialResult, failed_result, run_trial


@dataclass(frozen=True)
class RunConfig:
    task: str
    policy: str = "oracle"
    trials: int = 10
    seed: int = 0
    split: str = "test"
    pose_noise: str = "30,20"
    json: str | None = None


def success_lower_bound(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson lower bound on the success probability after k of n."""
    if n == 0 or k == 0:
        return 0.0
    from scipy.stats import beta

    return float(beta.ppf(1.0 - confidence, k, n - k + 1))


def write_json_atomic(path: Path, payload: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(payload, f, indent=1)
    os.replace(tmp, path)


def summarize(cfg: RunConfig, results: list[TrialResult]) -> dict:
    k = sum(r.success for r in results)
    n = len(results)
    return {
        "task": cfg.task, "policy": cfg.policy, "seed": cfg.seed, "split": cfg.split,
        "success_rate": k / n if n else 0.0, "successes": k, "n_trials": n,
        "success_lower_bound_95": success_lower_bound(k, n), "config": asdict(cfg),
        "trials": [r.to_json() for r in results],
    }


def format_table(results: list[TrialResult]) -> str:
    head = f"{'trial':>5} {'seed':>5} {'shape':>6} {'outcome':<8} {'failure':<22} {'t_err[mm]':>9} {'r_err[deg]':>10} {'time[s]':>7}"
    lines = [head, "-" * len(head)]
    for i, r in enumerate(results):
        total = sum(r.timings.values())
        lines.append(f"{i:>5} {r.seed:>5} {r.shape_seed:>6} {'success' if r.success else 'FAIL':<8} "
                     f"{(r.failure or '-'):<22} {r.t_err_mm:>9.1f} {r.r_err_deg:>10.1f} {total:>7.1f}")
    return "\n".join(lines)


def parse_args(argv: list[str] | None) -> RunConfig:
    p = argparse.ArgumentParser(prog="python -m simassembly.run", description="Robot assembly trials in MuJoCo.")
    p.add_argument("--task", required=True, help=f"one of: {', '.join(task_names())}")
    p.add_argument("--policy", default="oracle", help=f"one of: {', '.join(POLICY_NAMES)} [oracle]")
    p.add_argument("--trials", type=int, default=10, help="number of trials [10]")
    p.add_argument("--seed", type=int, default=0, help="base seed; trial i uses seed+i [0]")
    p.add_argument("--split", default="test", help=f"shape split, one of {', '.join(SPLITS)} [test]")
    p.add_argument("--pose-noise", default="30,20", help="noisy-oracle error MM,DEG [30,20]")
    p.add_argument("--json", default=None, help="write results here (rewritten after each trial)")
    a = p.parse_args(argv)
    return RunConfig(task=a.task, policy=a.policy, trials=a.trials, seed=a.seed, split=a.split,
                     pose_noise=a.pose_noise, json=a.json)


def validate(cfg: RunConfig) -> None:
    from .errors import ConfigError, UnknownNameError

    if cfg.trials < 1:
        raise ConfigError(f"--trials {cfg.trials}: must be >= 1")
    if cfg.seed < 0:
        raise ConfigError(f"--seed {cfg.seed}: must be >= 0")
    if cfg.split not in SPLITS:
        raise UnknownNameError("split", cfg.split, SPLITS)


def main(argv: list[str] | None = None) -> int:
    cfg = parse_args(argv)
    try:
        validate(cfg)
        task = get_task(cfg.task)
        policy = make_policy(cfg.policy, pose_noise=cfg.pose_noise)
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from tqdm import tqdm

    results: list[TrialResult] = []
    t0 = time.perf_counter()
    bar = tqdm(range(cfg.trials), desc=f"{cfg.task}/{cfg.policy}", unit="trial", file=sys.stderr)
    for i in bar:
        try:
            r = run_trial(task, policy, cfg.seed + i, split=cfg.split)
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # a bug in one trial must not lose the others: record it and go on
            traceback.print_exc(file=sys.stderr)
            r = failed_result(task, policy, cfg.seed + i, cfg.split, "internal_error", f"{type(exc).__name__}: {exc}")
        results.append(r)
        k = sum(x.success for x in results)
        bar.set_postfix_str(f"{k}/{len(results)} ok")
        if cfg.json:
            write_json_atomic(Path(cfg.json), summarize(cfg, results))
    bar.close()
    s = summarize(cfg, results)
    print(format_table(results))
    print(f"\n{cfg.task} / {cfg.policy}: {s['successes']}/{s['n_trials']} successes "
          f"({100 * s['success_rate']:.0f}%), 95% lower bound {100 * s['success_lower_bound_95']:.0f}% "
          f"[{time.perf_counter() - t0:.0f} s]")
    if any(not math.isfinite(r.t_err_mm) for r in results):
        print("warning: some final errors are not finite", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
