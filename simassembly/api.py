"""The Python API: evaluate a policy on the suite's tasks from a script or a notebook, with the CLI's defaults.

    import simassembly
    ev = simassembly.evaluate("twobytwo", tasks=["bread", "plug"], trials=10)   # a spec, as run --policy takes
    ev = simassembly.evaluate(MyPolicy(), tasks=["bread"], trials=10)           # or an object of this process
    print(ev.table())
    ev.save("results/mine")                      # one results file per task, the format of run --out
    again = simassembly.Evaluation.load(sorted(Path("results/mine").glob("*.json")))

Everything :func:`evaluate` takes is a field of the run spec (``eval/spec.py``), with the same defaults as
``python -m simassembly.run``: the realistic sensor, the test split, seeds ``seed..seed+trials-1``. The trials run
through the same batch runner on the same pool as the CLI's, so a seed gives the same trial here and there.

A policy object (a :class:`~simassembly.policies.Policy` the caller made, e.g. wrapping its own network) runs
in this process: ``workers`` must be 1, it is labelled ``object://<its name>`` and identified by its
``fingerprint``; the caller keeps it and closes it. A spec string may run on more workers (each builds its
own). Only the built-in oracles may see the true poses.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from .errors import ConfigError
from .eval.batch import Batch, run_batches
from .eval.results import format_table, open_run_store, success_lower_bound, summarize, trial_from_json
from .eval.runner import LocalPool
from .eval.spec import RunSpec, run_identity
from .eval.store import SCHEMA, TrialStore
from .eval.trial import TrialResult
from .outputs import to_standard_json, write_json_atomic
from .policies import IN_PROCESS_SCHEME, Policy, make_policy
from .policies.boundary import GuardedPolicy
from .sim.sensor import DEFAULT_SENSOR
from .tasks import get_task

_LABEL_CHARS = re.compile(r"[^A-Za-z0-9_.+-]+")


@dataclass(frozen=True)
class Evaluation:
    """What :func:`evaluate` measured: one results document per task (a results file's content: the summary,
    the identity and every trial)."""

    runs: tuple[dict, ...]

    def __post_init__(self) -> None:
        for i, run in enumerate(self.runs):
            if not isinstance(run, Mapping) or run.get("schema") != SCHEMA or not isinstance(run.get("trials"), list):
                raise ConfigError(f"Evaluation.runs[{i}]: not a results document of schema {SCHEMA!r}")

    @property
    def tasks(self) -> list[str]:
        return [run["task"] for run in self.runs]

    def trials(self, task: str | None = None) -> list[TrialResult]:
        """Every trial (of ``task``), type-checked, in task then seed order."""
        if task is not None and task not in self.tasks:
            raise ConfigError(f"task {task!r}: this evaluation has {', '.join(self.tasks)}")
        return [trial_from_json(t, f"{run['task']}.trials[{i}]") for run in self.runs if task in (None, run["task"])
                for i, t in enumerate(run["trials"])]

    @property
    def successes(self) -> int:
        return sum(run["successes"] for run in self.runs)

    @property
    def n_trials(self) -> int:
        """Counted trials (a policy's own failures, ``policy_error``, are not results)."""
        return sum(run["n_trials"] for run in self.runs)

    @property
    def success_rate(self) -> float | None:
        return self.successes / self.n_trials if self.n_trials else None

    def table(self) -> str:
        """A Markdown table: per task and overall, successes, the rate and its one-sided 95% Clopper-Pearson
        lower bound (the bound ``run`` prints), the sensor and the failure reasons."""
        lines = ["| task | policy | sensor | successes | rate | 95% lower bound | failures |", "|---|---|---|---|---|---|---|"]
        for run in self.runs:
            fails: dict[str, int] = {}
            for t in run["trials"]:
                if not t["success"]:
                    fails[t["failure"]] = fails.get(t["failure"], 0) + 1
            lines.append(f"| {run['task']} | {run['policy']} | {run['sensor']} | {run['successes']}/{run['n_trials']} | "
                         f"{_pct(run['success_rate'])} | {_pct(run['success_lower_bound_95'])} | "
                         f"{', '.join(f'{k} x{v}' for k, v in sorted(fails.items())) or '-'} |")
        if len(self.runs) > 1:
            k, n = self.successes, self.n_trials
            lines.append(f"| all | | | {k}/{n} | {_pct(self.success_rate)} | {_pct(success_lower_bound(k, n))} | |")
        return "\n".join(lines)

    def trial_table(self, task: str) -> str:
        """``run``'s per-trial table of ``task``."""
        return format_table(self.trials(task))

    def save(self, folder: str | Path) -> list[Path]:
        """One results file per task, ``folder/<task>.json``, in the format of ``run --out`` (so ``run --resume``
        and the HTML report read it); returns the paths."""
        folder = Path(folder)
        paths = []
        for run in self.runs:
            path = folder / f"{run['task']}.json"
            write_json_atomic(path, run)
            paths.append(path)
        return paths

    @classmethod
    def load(cls, paths: Iterable[str | Path]) -> Evaluation:
        """The evaluation of results files (``run --out``'s or :meth:`save`'s); each is type-checked."""
        runs = []
        for p in paths:
            try:
                raw = json.loads(Path(p).read_text())
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise ConfigError(f"{p}: not a readable results file ({exc})") from None
            runs.append(raw)
        ev = cls(tuple(runs))
        ev.trials()  # every trial type-checked now, not when first read
        return ev


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f}%"


def _policy_spec(policy: str | Policy, workers: int) -> tuple[str, Policy | None]:
    if isinstance(policy, str):
        return policy, None
    if isinstance(policy, Policy):
        if workers != 1:
            raise ConfigError(f"workers={workers}: a policy object runs in this process only; use workers=1, or give "
                              "a spec (package.module:Factory) that each worker can build")
        guarded = GuardedPolicy(policy, "policy object")  # refuses uses_ground_truth (pass the spec 'oracle' for it)
        label = _LABEL_CHARS.sub("-", guarded.name).strip("-") or "policy"
        return IN_PROCESS_SCHEME + label, guarded
    raise ConfigError(f"policy {policy!r}: expected a policy spec (str) or a simassembly.policies.Policy object")


def evaluate(policy: str | Policy, tasks: str | Sequence[str] = ("bread",), trials: int = 10, seed: int = 0,
             sensor: str | None = None, sensor_noise_scale: float = 1.0, split: str = "test",
             options: Mapping[str, object] | Sequence[str] = (), outline_refinement: bool = True, workers: int = 1,
             out: str | Path | None = None, fresh: bool = False, progress: bool = False) -> Evaluation:
    """Run ``trials`` trials of each task with ``policy`` and return what they measured.

    ``policy``: a spec (``"twobytwo"``, ``"oracle"``, ``"package.module:Factory"``, ``"remote://HOST:PORT"``) or a
    :class:`~simassembly.policies.Policy` object; ``options``: its options (a mapping, or ``KEY=VALUE`` texts);
    ``sensor``: a preset name, None for the CLI's default (``realistic``). ``out``: a folder that keeps one results
    file per task, written after every trial and continued by the next call with the same arguments (``fresh``:
    start them over). Every argument is checked before the first trial; a bad one is a
    :class:`~simassembly.errors.ConfigError` naming it.
    """
    tasks = [tasks] if isinstance(tasks, str) else list(tasks)
    if not tasks:
        raise ConfigError("tasks: name at least one task")
    spec_text, obj = _policy_spec(policy, workers)
    opts = tuple(f"{k}={v}" for k, v in options.items()) if isinstance(options, Mapping) else tuple(options)
    specs = [RunSpec(task=get_task(t).name, policy=spec_text, policy_options=opts, sensor=sensor or DEFAULT_SENSOR,
                     sensor_noise_scale=sensor_noise_scale, outline_refinement=outline_refinement, split=split, seed=seed,
                     trials=trials) for t in tasks]
    task_specs = {s.task: get_task(s.task) for s in specs}
    fingerprints = {s.task: obj.fingerprint if obj is not None else _fingerprint(s) for s in specs}
    pool = LocalPool(workers)
    stores: list[TrialStore | None] = []
    try:
        for s in specs:
            if obj is not None:
                pool.adopt(s.policy, s.task, obj, s.policy_options)
            stores.append(_open(Path(out) / f"{s.task}.json", s, task_specs[s.task], fingerprints[s.task], fresh)
                          if out is not None else None)
        batches = [Batch(task_specs[s.task], s, st) for s, st in zip(specs, stores, strict=True)]
        run_batches(batches, pool, _keep_summary(fingerprints), progress="evaluate" if progress else None)
        return Evaluation(tuple(_document(b, fingerprints[b.spec.task]) for b in batches))
    finally:
        pool.close()
        for st in stores:
            if st is not None:
                st.close()


def _fingerprint(spec: RunSpec) -> str | None:
    """The model's fingerprint, from the policy built once here (which also checks the spec and its options)."""
    policy = make_policy(spec.policy, task=spec.task, options=spec.policy_options)
    try:
        return policy.fingerprint
    finally:
        policy.close()


def _open(path: Path, spec: RunSpec, task, fingerprint: str | None, fresh: bool) -> TrialStore:
    """The task's results file under ``out``: continued when it exists (refused when another run wrote it)."""
    return open_run_store(path, spec, task, fingerprint, resume=path.exists() and not fresh, fresh=fresh)


def _results(batch: Batch) -> list[TrialResult]:
    held = [trial_from_json(r, str(batch.store.path)) for r in batch.store.records] if batch.store is not None else []
    ran = {r.seed: r for r in batch.results.values()}
    return sorted({**{r.seed: r for r in held}, **ran}.values(), key=lambda r: r.seed)


def _keep_summary(fingerprints: Mapping[str, str | None]):
    def keep(batch: Batch, cell, result: TrialResult) -> None:
        if batch.store is not None:
            doc = summarize(batch.spec, _results(batch), batch.task.sha256, fingerprints[batch.spec.task])
            batch.store.extra = {k: v for k, v in doc.items() if k != "trials"}

    return keep


def _document(batch: Batch, fingerprint: str | None) -> dict:
    """The results document of a finished batch: what its results file holds."""
    results = _results(batch)
    summary = summarize(batch.spec, results, batch.task.sha256, fingerprint)
    identity = run_identity(batch.spec, batch.task, fingerprint)
    store = TrialStore(Path(f"{batch.spec.task}.json"), identity, records=[r.to_json() for r in results],
                       extra={k: v for k, v in summary.items() if k != "trials"})
    return to_standard_json(store.document())  # as the file holds it: null, never NaN


__all__ = ["Evaluation", "evaluate"]
