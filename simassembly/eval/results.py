"""A run's results file: the summary, the table, atomic writes and what ``--resume`` may continue.

The file is ``{task, policy, seed, split, success_rate, ..., config, task_file_sha256, policy_fingerprint,
trials: [...]}``, standard JSON (``null`` where a number is undefined, never ``NaN``), rewritten
atomically after every trial. Trials that ended in an infrastructure failure (:data:`INFRASTRUCTURE_FAILURES`:
the policy or its server failed, not the robot) are kept in the file but excluded from the success rate,
and ``--resume`` runs them again. On ``--resume`` every field of every trial is type-checked and a file
that fails is refused before anything is rewritten.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import MISSING, asdict, fields
from pathlib import Path
from typing import IO

from ..control.insertion import InsertionOutcome
from ..errors import ConfigError
from ..policies import options_tuple
from ..sim.sensor import get_sensor, perception_tag
from ..tasks import TaskSpec
from .runner import RunConfig
from .stages import STAGES, Stage
from .trial import TrialResult

# Keys of the results file's "config" that must match for --resume (the rest: how, not what, was run).
RESUME_KEYS = ("task", "policy", "policy_options", "seed", "split", "sensor", "sensor_noise_scale", "outline_refinement")
INFRASTRUCTURE_FAILURES = ("policy_error",)


def success_lower_bound(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson lower bound on the success probability after k of n."""
    if n == 0 or k == 0:
        return 0.0
    from scipy.stats import beta

    return float(beta.ppf(1.0 - confidence, k, n - k + 1))


def to_standard_json(value: object) -> object:
    """``value`` with every non-finite float replaced by ``None`` (JSON has no NaN or Infinity)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: to_standard_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_standard_json(v) for v in value]
    return value


def replace_atomically(path: Path, write: Callable[[IO], object], binary: bool = False) -> None:
    """Write ``path`` through ``write(file)`` into a temp file beside it, fsync, then rename over it: readers
    see old or new, never half. ``path`` must be a plain file path (the caller resolves links first)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        umask = os.umask(0)
        os.umask(umask)
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"newline": ""})) as f:
            os.fchmod(f.fileno(), 0o666 & ~umask)  # mkstemp's 0600 would hide results from other users
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(path: Path, payload: dict) -> None:
    """``payload`` as standard JSON (no NaN), replaced atomically (:func:`replace_atomically`)."""
    replace_atomically(path, lambda f: json.dump(to_standard_json(payload), f, indent=1, allow_nan=False))


def task_file_digest(task: TaskSpec) -> str | None:
    """sha256 of the task file as it was read, so --resume notices a task that changed under it."""
    return task.sha256


def counted(results: list[TrialResult]) -> list[TrialResult]:
    """The trials a success rate counts: all but infrastructure failures."""
    return [r for r in results if r.failure not in INFRASTRUCTURE_FAILURES]


def run_perception(cfg: RunConfig, version: int | None = None) -> str:
    """The perception tag of a run's clouds (``sim/sensor.py``, :func:`perception_tag`): its sensor's, in the
    pipeline ``version`` (today's by default)."""
    sensor = get_sensor(cfg.sensor, cfg.sensor_noise_scale)
    return perception_tag(sensor) if version is None else perception_tag(sensor, version)


def summarize(cfg: RunConfig, results: list[TrialResult], task_sha256: str | None = None,
              policy_fingerprint: str | None = None) -> dict:
    results = sorted(results, key=lambda r: r.seed)
    scored = counted(results)
    k, n = sum(r.success for r in scored), len(scored)
    return {
        "task": cfg.task, "policy": cfg.policy, "seed": cfg.seed, "split": cfg.split,
        "success_rate": k / n if n else None, "successes": k, "n_trials": n,
        "n_infrastructure_failures": len(results) - n,
        "success_lower_bound_95": success_lower_bound(k, n), "config": asdict(cfg),
        "task_file_sha256": task_sha256, "policy_fingerprint": policy_fingerprint,
        "perception": run_perception(cfg), "trials": [r.to_json() for r in results],
    }


def format_table(results: list[TrialResult]) -> str:
    head = (f"{'trial':>5} {'seed':>5} {'shape':>6} {'outcome':<8} {'failure':<22} {'t_err[mm]':>9} {'r_err[deg]':>10} "
            f"{'stage':<9} {'policy[ms]':>10} {'time[s]':>7}")
    lines = [head, "-" * len(head)]
    for i, r in enumerate(results):
        total = sum(r.timings.values())
        outcome = "success" if r.success else "INFRA" if r.failure in INFRASTRUCTURE_FAILURES else "FAIL"
        latency = f"{1000 * r.timings['predict']:>10.0f}" if "predict" in r.timings else f"{'-':>10}"
        lines.append(f"{i:>5} {r.seed:>5} {r.shape_seed:>6} {outcome:<8} "
                     f"{(r.failure or '-'):<22} {r.t_err_mm:>9.1f} {r.r_err_deg:>10.1f} {r.stage:<9} {latency} {total:>7.1f}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- resume
_TRIAL_FIELDS = {f.name for f in fields(TrialResult)}
_REQUIRED_TRIAL_FIELDS = {f.name for f in fields(TrialResult) if f.default is MISSING and f.default_factory is MISSING}
_INT_FIELDS = ("seed", "shape_seed")
_STR_FIELDS = ("task", "policy", "detail")
_FLOAT_FIELDS = ("t_err_mm", "r_err_deg", "pred_err_a_mm", "pred_err_a_deg", "pred_err_b_mm", "pred_err_b_deg",
                 "outline_turn_deg", "sim_time")


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: object) -> bool:
    return (isinstance(v, (int, float)) and not isinstance(v, bool)) and math.isfinite(v)


def _pose_ok(v: object) -> bool:
    return v is None or (isinstance(v, list) and len(v) == 4 and all(
        isinstance(row, list) and len(row) == 4 and all(_is_number(x) for x in row) for row in v))


def trial_from_json(t: object, where: str) -> TrialResult:
    """One trial of a results file, every field type-checked; ConfigError names the field and its value."""
    if not isinstance(t, dict):
        raise ConfigError(f"{where} is not an object")
    missing = sorted(_REQUIRED_TRIAL_FIELDS - set(t))
    if missing:
        raise ConfigError(f"{where} is malformed (missing {', '.join(missing)})")
    unknown = sorted(set(t) - _TRIAL_FIELDS)
    if unknown:
        raise ConfigError(f"{where} has unknown field {unknown[0]!r}")

    def bad(key: str, want: str) -> ConfigError:
        return ConfigError(f"{where}.{key} = {t[key]!r}: expected {want}")

    for key in _INT_FIELDS:
        if not _is_int(t[key]) or t[key] < 0:
            raise bad(key, "a non-negative integer (not a boolean)")
    for key in _STR_FIELDS:
        if not isinstance(t[key], str):
            raise bad(key, "a string")
    if not isinstance(t["success"], bool):
        raise bad("success", "true or false")
    if t["failure"] is not None and not isinstance(t["failure"], str):
        raise bad("failure", "a string or null")
    if t["success"] == (t["failure"] is not None):
        raise ConfigError(f"{where}: success = {t['success']} with failure = {t['failure']!r}: a trial succeeds xor names its failure")
    values = {}
    for key in _FLOAT_FIELDS:
        if key in t:
            v = t[key]
            undefined = v is None or (isinstance(v, float) and math.isnan(v))  # NaN: files of earlier versions
            if not undefined and not _is_number(v):
                raise bad(key, "a finite number or null")
            values[key] = float("nan") if undefined else float(v)
    timings = t.get("timings", {})
    if not isinstance(timings, dict) or not all(isinstance(k, str) and _is_number(v) for k, v in timings.items()):
        raise bad("timings", "a mapping of names to finite numbers [s]")
    for key in ("final_pose_a", "final_pose_b"):
        if key in t and not _pose_ok(t[key]):
            raise bad(key, "a 4x4 list of finite numbers or null")
    if "stage" in t:  # files of earlier versions have none: the default
        if t["stage"] not in STAGES:
            raise bad("stage", f"one of {', '.join(STAGES)}")
        if (t["stage"] == Stage.ASSEMBLED) != t["success"]:
            raise ConfigError(f"{where}: success = {t['success']} with stage = {t['stage']!r}: "
                              "a trial is assembled iff it succeeds")
    if t.get("insertion") is not None:  # files of earlier versions have none
        InsertionOutcome.from_json(t["insertion"], f"{where}.insertion")  # validated; kept as the mapping it is
    rest = {k: v for k, v in t.items() if k not in values and k != "timings"}
    return TrialResult(**rest, **values, timings={k: float(v) for k, v in timings.items()})


def load_results(path: Path, cfg: RunConfig, task_sha256: str | None, policy_fingerprint: str | None = None,
                 outline_applies: bool = True) -> list[TrialResult]:
    """The finished trials of a results file that ``cfg`` may continue (infrastructure failures left out, so
    they run again); ConfigError names what does not fit. Nothing is written here. ``outline_applies``: the
    task's family promises an outline (tasks/outline.py), so a file from before the outline refinement planned
    differently from a run with it on."""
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
    old, new = dict(raw["config"]), asdict(cfg)
    for key, value in (("sensor", "ideal"), ("sensor_noise_scale", 1.0)):  # files from before the sensor model scanned
        old.setdefault(key, value)                                           # with the exact render
    if outline_applies:  # files from before the outline refinement planned with the policy's estimate as given
        old.setdefault("outline_refinement", False)
    else:  # the refinement never acts on this task: either setting continues the file
        old["outline_refinement"] = cfg.outline_refinement
    try:
        old["policy_options"] = options_tuple(old.get("policy_options"))
    except ConfigError:
        old["policy_options"] = old.get("policy_options")
    new["policy_options"] = options_tuple(new["policy_options"])
    diff = [f"{k}: {old.get(k)!r} in the file, {new[k]!r} now" for k in RESUME_KEYS if old.get(k) != new[k]]
    if diff:
        raise ConfigError(f"--resume: {str(path)!r} belongs to another run ({'; '.join(diff)}); "
                          "use the file's settings or another --json path")
    # a file from before perception versions were recorded scanned with version 1; the ideal sensor's clouds
    # are the exact render in every version
    old_perception, now = raw.get("perception", run_perception(cfg, version=1)), run_perception(cfg)
    if now != "exact" and old_perception != now:
        raise ConfigError(f"--resume: {str(path)!r} holds clouds of perception {old_perception!r}, this code scans with "
                          f"{now!r} (sim/sensor.py, PERCEPTION_VERSION): its trials would mix two pipelines; start a new "
                          "--json file")
    old_sha = raw.get("task_file_sha256")
    if old_sha and task_sha256 and old_sha != task_sha256:
        raise ConfigError(f"--resume: task file of {cfg.task!r} changed since {str(path)!r} was written; "
                          "its trials would not be comparable: start a new --json file")
    old_fp = raw.get("policy_fingerprint")
    if old_fp and policy_fingerprint and old_fp != policy_fingerprint:
        raise ConfigError(f"--resume: {str(path)!r} was written by another model of policy {cfg.policy!r} "
                          f"(fingerprint {old_fp[:12]}... in the file, {policy_fingerprint[:12]}... now, e.g. another "
                          "checkpoint): its trials would mix two networks; start a new --json file")
    want = set(range(cfg.seed, cfg.seed + cfg.trials))
    results: dict[int, TrialResult] = {}
    for i, t in enumerate(raw["trials"]):
        r = trial_from_json(t, f"--resume: {str(path)!r}: trials[{i}]")
        if r.task != cfg.task or r.policy != cfg.policy:
            raise ConfigError(f"--resume: {str(path)!r}: trials[{i}] is a {r.task}/{r.policy} trial, not {cfg.task}/{cfg.policy}")
        if r.seed in results:
            raise ConfigError(f"--resume: {str(path)!r}: seed {r.seed} appears twice")
        if r.seed not in want:
            raise ConfigError(f"--resume: {str(path)!r} holds seed {r.seed}, outside this run's seeds "
                              f"{cfg.seed}..{cfg.seed + cfg.trials - 1}; use --trials >= {r.seed - cfg.seed + 1}")
        results[r.seed] = r
    return [r for r in results.values() if r.failure not in INFRASTRUCTURE_FAILURES]
