"""A run's results: the summary, the table, atomic writes, and how a run's trials are stored and resumed.

A run's results file is a trial store (``eval/store.py``) whose header also holds the run's summary: ``{schema,
identity, task, policy, seed, split, success_rate, ..., config, task_file_sha256, policy_fingerprint, sensor,
perception, trials: [...]}``, standard JSON (``null`` where a number is undefined, never ``NaN``), rewritten
atomically after every trial. Trials that ended in an infrastructure failure (:data:`INFRASTRUCTURE_FAILURES`:
the policy or its server failed, not the robot) are kept in the file but excluded from the success rate, and
``--resume`` runs them again. On ``--resume`` every field of every trial is type-checked (:func:`decode_trial`)
and a file that fails is refused before anything is rewritten; a file of schema 1 reads through
:func:`run_file_v1`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import MISSING, asdict, fields
from pathlib import Path

from ..control.insertion import InsertionOutcome
from ..errors import ConfigError
from ..policies import options_tuple
from ..sim.sensor import perception_tag
from ..tasks import TaskSpec
from .spec import RunSpec, run_identity
from .stages import STAGES, Stage
from .store import TrialStore
from .trial import TrialResult

INFRASTRUCTURE_FAILURES = ("policy_error",)


def success_lower_bound(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson lower bound on the success probability after k of n."""
    if n == 0 or k == 0:
        return 0.0
    from scipy.stats import beta

    return float(beta.ppf(1.0 - confidence, k, n - k + 1))


def task_file_digest(task: TaskSpec) -> str | None:
    """sha256 of the task file as it was read, so --resume notices a task that changed under it."""
    return task.sha256


def counted(results: list[TrialResult]) -> list[TrialResult]:
    """The trials a success rate counts: all but infrastructure failures."""
    return [r for r in results if r.failure not in INFRASTRUCTURE_FAILURES]


def summarize(cfg: RunSpec, results: list[TrialResult], task_sha256: str | None = None,
              policy_fingerprint: str | None = None) -> dict:
    """A batch's summary: its counts, success rate and lower bound, its spec (``config``), and its trials."""
    results = sorted(results, key=lambda r: r.seed)
    scored = counted(results)
    k, n = sum(r.success for r in scored), len(scored)
    return {
        "task": cfg.task, "policy": cfg.policy, "seed": cfg.seed, "split": cfg.split,
        "success_rate": k / n if n else None, "successes": k, "n_trials": n,
        "n_infrastructure_failures": len(results) - n,
        "success_lower_bound_95": success_lower_bound(k, n), "config": asdict(cfg),
        "task_file_sha256": task_sha256, "policy_fingerprint": policy_fingerprint,
        "sensor": cfg.sensor, "perception": perception_tag(cfg.sensor_model()), "trials": [r.to_json() for r in results],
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


def decode_trial(t: object, where: str) -> dict:
    """A run's stored trial (``eval/store.py``), every field type-checked (:func:`trial_from_json`)."""
    trial_from_json(t, where)
    return t  # type: ignore[return-value]


def run_file_v1(spec: RunSpec, identity: Mapping[str, object]) -> Callable[[dict], dict]:
    """How a run's results file of schema 1 (``config``, ``task_file_sha256``, ``policy_fingerprint``,
    ``perception`` beside its trials) reads as today's store of ``spec`` whose identity is ``identity``.

    What the file recorded is compared as recorded; what it could not record is what that code did: no
    ``sensor`` is the exact render (files from before the sensor model), no ``outline_refinement`` where the
    refinement acts is off (files from before it), no ``perception`` of a real sensor is version 1. The
    planner and control versions are today's (they were recorded first in schema 2)."""

    def migrate(raw: dict) -> dict:
        cfg = raw.get("config")
        if not isinstance(cfg, dict):
            raise ConfigError("a results file of an earlier simassembly without its 'config'; start a new one")
        old = json.loads(json.dumps(identity))
        for key in ("task", "policy", "split"):
            old[key] = cfg.get(key)
        try:
            old["policy_options"] = [list(kv) for kv in options_tuple(cfg.get("policy_options"))]
        except ConfigError:
            old["policy_options"] = cfg.get("policy_options")
        old["sensor"] = cfg.get("sensor", "ideal")
        old["sensor_noise_scale"] = cfg.get("sensor_noise_scale", 1.0)
        if old["sensor"] != spec.sensor or old["sensor_noise_scale"] != spec.sensor_noise_scale:
            old["sensor_sha256"] = None  # another sensor: its digest was never recorded
        if "outline_refinement" in identity:
            old["outline_refinement"] = cfg.get("outline_refinement", False)
        for key in ("task_file_sha256", "policy_fingerprint"):  # as recorded: a null one is not taken on trust
            old[key] = raw.get(key)
        old["versions"]["perception"] = raw.get("perception", "exact" if old["sensor"] == "ideal" else "v1")
        if identity["versions"]["perception"] == "exact":  # the ideal sensor's clouds are the same in every version
            old["versions"]["perception"] = "exact"
        return {"identity": old, "seed": cfg.get("seed"), "trials": raw["trials"]}

    return migrate


def check_run_seeds(store, spec: RunSpec, task: TaskSpec | None = None) -> None:
    """Refuse a results file of another base seed, or holding a trial of another task or policy, or outside
    ``spec``'s seeds; with ``task``, also a trial the run could not have measured: a shape seed that is not the
    one its seed draws on the split, or a success whose final error exceeds the task's tolerance."""
    old_seed = store.stored.get("seed")
    if old_seed is not None and old_seed != spec.seed:
        raise ConfigError(f"--resume: {str(store.path)!r} belongs to another run (seed: {old_seed!r} in the file, "
                          f"{spec.seed!r} now); use the file's --seed or another --out path")
    for rec in store.records:
        if rec["task"] != spec.task or rec["policy"] != spec.policy:
            raise ConfigError(f"--resume: {str(store.path)!r}: seed {rec['seed']} is a {rec['task']}/{rec['policy']} "
                              f"trial, not {spec.task}/{spec.policy}")
        if rec["seed"] not in spec.seeds:
            raise ConfigError(f"--resume: {str(store.path)!r} holds seed {rec['seed']}, outside this run's seeds "
                              f"{spec.seed}..{spec.seed + spec.trials - 1}; use --trials >= {rec['seed'] - spec.seed + 1}")
        if task is not None:
            _check_measurable(store, rec, spec, task)


def _check_measurable(store, rec: dict, spec: RunSpec, task: TaskSpec) -> None:
    from .trial import trial_shape_seed

    where = f"--resume: {str(store.path)!r}: seed {rec['seed']}"
    want = trial_shape_seed(task, rec["seed"], spec.split)
    if rec["shape_seed"] != want:
        raise ConfigError(f"{where} has shape_seed {rec['shape_seed']}, but that seed draws shape {want} on the "
                          f"{spec.split} split: the file was not written by this run; start a new --out file")
    tol_mm, tol_deg = 1000 * task.success.max_translation, math.degrees(task.success.max_rotation)
    if rec["success"] and not (_finite_le(rec.get("t_err_mm"), tol_mm) and _finite_le(rec.get("r_err_deg"), tol_deg)):
        raise ConfigError(f"{where} is a success with a final error of {rec.get('t_err_mm')} mm, {rec.get('r_err_deg')} deg, "
                          f"beyond the task's tolerance ({tol_mm:g} mm, {tol_deg:g} deg): not a trial this run measured")


def _finite_le(value: object, limit: float) -> bool:
    return _is_number(value) and float(value) <= limit + 1e-9


def open_run_store(path: Path, spec: RunSpec, task: TaskSpec, fingerprint: str | None, resume: bool = True,
                   fresh: bool = False, lock: bool = True) -> TrialStore:
    """A run's results file as a trial store: continued (``resume``: refused when another run wrote it, or when
    it holds trials outside ``spec``'s seeds) or started over (``fresh``; an existing file is refused without
    either, so nothing is lost by a repeated command). Infrastructure failures are forgotten, so they run again.
    ``lock``: hold the file's lock until the store is closed."""
    if resume and not path.is_file():
        raise ConfigError(f"--resume: results file {str(path)!r} does not exist; run without --resume to start it")
    if not resume and not fresh and path.exists():
        raise ConfigError(f"--out {str(path)!r}: exists; --resume continues it, --fresh starts it over")
    identity = run_identity(spec, task, fingerprint)
    store = TrialStore.open(path, identity, decode=decode_trial, fresh=not resume, what="--out", lock=lock,
                            migrate_v1=run_file_v1(spec, identity))
    try:
        check_run_seeds(store, spec, task)
    except ConfigError:
        store.close()
        raise
    store.discard(lambda r: r["failure"] not in INFRASTRUCTURE_FAILURES)
    return store


def load_results(path: Path, spec: RunSpec, task: TaskSpec, fingerprint: str | None = None) -> list[TrialResult]:
    """The finished trials of the results file ``path`` that a run of ``spec`` may continue (read only);
    ConfigError names what does not fit."""
    store = open_run_store(Path(path), spec, task, fingerprint, resume=True, lock=False)
    return [trial_from_json(r, str(path)) for r in store.records]
