"""A run's results file: the summary, the table, atomic writes and what ``--resume`` may continue.

The file is ``{task, policy, seed, split, success_rate, ..., config, task_file_sha256, trials: [...]}``,
rewritten atomically after every trial.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import MISSING, asdict, fields
from pathlib import Path

from ..errors import ConfigError
from ..tasks import TaskSpec
from .runner import RunConfig
from .trial import TrialResult

# Keys of the results file's "config" that must match for --resume (the rest: how, not what, was run).
RESUME_KEYS = ("task", "policy", "seed", "split", "pose_noise")


def success_lower_bound(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson lower bound on the success probability after k of n."""
    if n == 0 or k == 0:
        return 0.0
    from scipy.stats import beta

    return float(beta.ppf(1.0 - confidence, k, n - k + 1))


def write_json_atomic(path: Path, payload: dict) -> None:
    """Write to a temp file beside ``path``, fsync, then rename over it: readers see old or new, never half."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        umask = os.umask(0)
        os.umask(umask)
        with os.fdopen(fd, "w") as f:
            os.fchmod(f.fileno(), 0o666 & ~umask)  # mkstemp's 0600 would hide results from other users
            json.dump(payload, f, indent=1)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def task_file_digest(task: TaskSpec) -> str | None:
    """sha256 of the task file as it was read, so --resume notices a task that changed under it."""
    return task.sha256


def summarize(cfg: RunConfig, results: list[TrialResult], task_sha256: str | None = None) -> dict:
    results = sorted(results, key=lambda r: r.seed)
    k = sum(r.success for r in results)
    n = len(results)
    return {
        "task": cfg.task, "policy": cfg.policy, "seed": cfg.seed, "split": cfg.split,
        "success_rate": k / n if n else 0.0, "successes": k, "n_trials": n,
        "success_lower_bound_95": success_lower_bound(k, n), "config": asdict(cfg),
        "task_file_sha256": task_sha256,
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


# ----------------------------------------------------------------------------- resume
_TRIAL_FIELDS = {f.name for f in fields(TrialResult)}


_REQUIRED_TRIAL_FIELDS = {f.name for f in fields(TrialResult) if f.default is MISSING and f.default_factory is MISSING}


def load_results(path: Path, cfg: RunConfig, task_sha256: str | None) -> list[TrialResult]:
    """The finished trials of a results file that ``cfg`` may continue; ConfigError names what does not fit."""
    if not path.is_file():
        raise ConfigError(f"--resume: results file {str(path)!r} does not exist; run without --resume to start it")
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"--resume: results file {str(path)!r} is not readable JSON ({exc}); "
                          "move it away or run without --resume to start over") from None
    if not isinstance(raw, dict) or not isinstance(raw.get("config"), dict) or not isinstance(raw.get("trials"), list):
        raise ConfigError(f"--resume: {str(path)!r} is not a simassembly results file "
                          "(expected an object with 'config' and 'trials')")
    old, new = raw["config"], asdict(cfg)
    diff = [f"{k}: {old.get(k)!r} in the file, {new[k]!r} now" for k in RESUME_KEYS if old.get(k) != new[k]]
    if diff:
        raise ConfigError(f"--resume: {str(path)!r} belongs to another run ({'; '.join(diff)}); "
                          "use the file's settings or another --json path")
    old_sha = raw.get("task_file_sha256")
    if old_sha and task_sha256 and old_sha != task_sha256:
        raise ConfigError(f"--resume: task file of {cfg.task!r} changed since {str(path)!r} was written; "
                          "its trials would not be comparable: start a new --json file")
    want = set(range(cfg.seed, cfg.seed + cfg.trials))
    results: dict[int, TrialResult] = {}
    for i, t in enumerate(raw["trials"]):
        if not isinstance(t, dict) or not _REQUIRED_TRIAL_FIELDS <= set(t) or not isinstance(t.get("seed"), int):
            missing = sorted(_REQUIRED_TRIAL_FIELDS - set(t)) if isinstance(t, dict) else ["(not an object)"]
            raise ConfigError(f"--resume: {str(path)!r}: trials[{i}] is malformed (missing {', '.join(missing) or 'an int seed'})")
        if t["seed"] in results:
            raise ConfigError(f"--resume: {str(path)!r}: seed {t['seed']} appears twice")
        if t["seed"] not in want:
            raise ConfigError(f"--resume: {str(path)!r} holds seed {t['seed']}, outside this run's seeds "
                              f"{cfg.seed}..{cfg.seed + cfg.trials - 1}; use --trials >= {t['seed'] - cfg.seed + 1}")
        results[t["seed"]] = TrialResult(**{k: v for k, v in t.items() if k in _TRIAL_FIELDS})
    return list(results.values())
