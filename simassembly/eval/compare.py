"""The policy comparison's library (front end: ``simassembly/compare.py``): its rows, its caches and its two runs.

* A row (:class:`Entry`) is a label, a policy spec and its options (:func:`choose_policies` reads ``--policies`` and
  ``--policy-opt LABEL:KEY=VALUE``); "all" is the oracle and each learned policy whose checkpoints exist.
* The robot trials of every (row, task) run through the one batch runner (``eval/batch.py``) on one pool. Each
  (row, task) is cached in a trial store (``eval/store.py``) at ``<out>/cache/robot/<label>__<task>.json`` keyed by
  :func:`~simassembly.eval.spec.run_identity` of its spec, task and model fingerprint (a checkpoint's SHA-256, a
  server's report): a store of another identity is a stale cache and is recomputed, never refused. Cache files of
  the earlier layout (``{"key": {...}, "trials": [...]}``) are recomputed the same way.
* The pose benchmark of every (row, task) is cached at ``<out>/cache/pose/<label>__<task>.json`` as
  ``{"identity", "identity_sha256", "result"}``, its identity the run identity's fields that the benchmark depends
  on (policy, options, fingerprint, task file, sensor and perception version) plus the number of shapes.

A row whose policy reports no fingerprint is never cached (nothing would tell two of its models apart), and a
trial the policy failed (``policy_error``) is never cached: it stops the run (:class:`PolicyError`).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import re
import sys
from collections.abc import Sequence
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError, PolicyError
from ..outputs import write_json_atomic
from ..policies import PolicyOptions, check_policy_spec, make_policy, parse_policy_options
from ..tasks import TaskSpec, get_task
from .backends import open_pool
from .batch import Batch, Cell, run_batches
from .results import INFRASTRUCTURE_FAILURES, decode_trial, trial_from_json
from .spec import RunSpec, identity_sha256, run_identity
from .store import TrialStore
from .trial import TrialResult

REFERENCE_POLICIES = ("oracle",)
NO_POSE_ROW = ("oracle", "noisy-oracle")  # handed the true poses: nothing to benchmark
FRESH_CHOICES = ("robot", "pose", "all")


# ------------------------------------------------------------------------------------------- rows
def learned_names() -> tuple[str, ...]:
    from ..policies import LEARNED_NAMES

    return LEARNED_NAMES


@dataclass(frozen=True)
class Entry:
    """One row of the comparison: its label, its policy spec and options."""

    label: str
    spec: str
    options: PolicyOptions = ()

    def run_spec(self, spec: RunSpec, task: TaskSpec) -> RunSpec:
        """``spec`` (the command's sensor, seeds, ...) for this row's policy on ``task``."""
        return dataclasses.replace(spec, task=task.name, policy=self.spec, policy_options=self.options)


def checkpoint_file(entry: Entry, task: str) -> Path | None:
    """The checkpoint a built-in learned policy uses for ``task`` (None for any other policy)."""
    if entry.spec not in learned_names():
        return None
    given = dict(entry.options).get("checkpoint")
    if given:
        return Path(given)
    from ..policies.learned import checkpoint_dir

    return checkpoint_dir(entry.spec) / f"{task}.pt"


def available_policies(tasks: list[str]) -> list[Entry]:
    """The oracle and every learned policy with a checkpoint for each task, in the registry's order."""
    out = [Entry(n, n) for n in REFERENCE_POLICIES]
    for name in learned_names():
        if all(checkpoint_file(Entry(name, name), t).exists() for t in tasks):
            out.append(Entry(name, name))
    return out


_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")  # a row name that is also a safe cache file name


def _listed(text: str) -> list[Entry]:
    entries = []
    for item in (x.strip() for x in text.split(",") if x.strip()):
        label, sep, spec = item.partition("=")
        label, spec = (label, spec) if sep else (item, item)
        if not _LABEL.match(label):
            raise ConfigError(f"--policies {item!r}: label {label!r} must be letters, digits, '_.+-' "
                              "(give LABEL=SPEC for a spec with ':' or '/')")
        try:
            check_policy_spec(spec, where="--policies")
        except ConfigError as exc:
            raise ConfigError(f"--policies: {exc}") from None
        entries.append(Entry(label, spec))
    return entries


def choose_policies(text: str, tasks: list[str], option_args: list[str] | None = None) -> list[Entry]:
    """``--policies`` (``all`` or ``SPEC``/``LABEL=SPEC`` items) and ``--policy-opt LABEL:KEY=VALUE`` -> entries."""
    entries = available_policies(tasks) if text == "all" else _listed(text)
    labels = [e.label for e in entries]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"--policies: a label appears twice in {', '.join(labels)}")
    per: dict[str, list[str]] = {}
    for text_opt in option_args or []:
        label, sep, kv = text_opt.partition(":")
        if not sep or label not in labels:
            raise ConfigError(f"--policy-opt {text_opt!r}: expected LABEL:KEY=VALUE with LABEL one of: {', '.join(labels)}")
        per.setdefault(label, []).append(kv)
    entries = [Entry(e.label, e.spec, parse_policy_options(per.get(e.label, []))) for e in entries]
    for e in entries:
        missing = [str(p) for p in (checkpoint_file(e, t) for t in tasks) if p is not None and not p.exists()]
        if missing:
            raise ConfigError(f"--policies {e.label}: no checkpoint {', '.join(missing)}; "
                              f"train it with: python -m simassembly.train_baselines --policies {e.spec}")
    return entries


def fingerprint(entry: Entry, task: str) -> str | None:
    """What identifies the model behind ``entry`` on ``task``: a built-in checkpoint's SHA-256 (read once), else
    what the policy reports (it is built once here, which also checks spec and options before any trial)."""
    ckpt = checkpoint_file(entry, task)
    if ckpt is not None:
        st = ckpt.stat()
        return _file_sha256(str(ckpt), st.st_mtime_ns, st.st_size)
    if entry.spec in REFERENCE_POLICIES:
        return "builtin:" + entry.spec
    policy = make_policy(entry.spec, task=task, options=entry.options)
    try:
        return policy.fingerprint
    finally:
        policy.close()


@functools.lru_cache(maxsize=256)
def _file_sha256(path: str, mtime_ns: int, size: int) -> str:
    """A checkpoint's hash, read once per run (robot and pose identities) unless the file changes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def training_budget(entry: Entry, task: str) -> str:
    """'<steps> steps, <min> min' from a learned checkpoint's info ('' for any other policy)."""
    p = checkpoint_file(entry, task)
    if p is None:
        return ""
    import torch

    info = torch.load(p, map_location="cpu", weights_only=True).get("info", {})
    steps, minutes = info.get("steps", 0), info.get("train_minutes", float("nan"))
    if info.get("init"):  # fine-tuned: count the training it started from too
        return (f"{steps + info.get('prior_steps', 0)} steps, {minutes + info.get('prior_minutes', 0.0):.1f} min "
                f"(fine-tuned {steps} steps on a {info.get('prior_steps', 0)}-step start)")
    return f"{steps} steps, {minutes:.1f} min"


# ------------------------------------------------------------------------------------------- robot trials
def _earlier_layout(raw: dict) -> dict:
    """A cache file of the earlier layout: its trials are of an identity no run has today, so they are recomputed."""
    return {"identity": {"earlier_layout": raw.get("key")}, "trials": []}


def open_robot_cache(path: Path, identity: dict, fresh: bool) -> TrialStore:
    """The robot cache of one (row, task): its trials if of ``identity``, else none (a cache recomputes)."""
    if not fresh and path.exists():
        try:
            json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, ValueError):
            fresh = True  # unreadable (e.g. a write cut short before atomic writes): recompute it
    return TrialStore.open(path, identity, decode=decode_trial, fresh=fresh, on_mismatch="discard",
                           what="compare's cache", migrate_v1=_earlier_layout)


def robot_batches(entries: Sequence[Entry], tasks: Sequence[str], spec: RunSpec, cache_dir: Path, fresh: bool) -> list[Batch]:
    """One batch per (row, task), each with its cache (none for a policy without a fingerprint), stores locked."""
    batches: list[Batch] = []
    try:
        for e in entries:
            for t in tasks:
                task = get_task(t)
                s, model = e.run_spec(spec, task), fingerprint(e, t)
                store = open_robot_cache(cache_dir / f"{e.label}__{task.name}.json", run_identity(s, task, model), fresh) \
                    if model else None
                batches.append(Batch(task, s, store, label=e.label))
    except BaseException:
        close_batches(batches)
        raise
    return batches


def close_batches(batches: Sequence[Batch]) -> None:
    for b in batches:
        if b.store is not None:
            b.store.close()


def _stop_on_policy_error(batch: Batch, cell: Cell, r: TrialResult) -> None:
    if r.failure in INFRASTRUCTURE_FAILURES:  # not a result: never cached, and the comparison would be wrong
        if batch.store is not None:
            batch.store.discard(lambda rec: rec["failure"] not in INFRASTRUCTURE_FAILURES)
        raise PolicyError(f"{batch.label} on {batch.task.name}, seed {r.seed}: {r.failure}: {r.detail}")


def batch_results(b: Batch) -> list[TrialResult]:
    """The batch's trials at its seeds: what ran in this call, else what its cache held."""
    out = []
    for s in b.spec.seeds:
        r = b.results.get((0, s))
        out.append(r if r is not None else trial_from_json(b.store.get(s), f"{b.store.path}: seed {s}"))
    return out


def run_robot(entries: Sequence[Entry], tasks: Sequence[str], spec: RunSpec, cache_dir: Path, fresh: bool = False,
              backend: str = "local", workers: int | None = 1, address: str | None = None,
              progress: bool = True) -> tuple[dict[tuple[str, str], list[TrialResult]], int]:
    """The trials ``spec.seeds`` of every (row, task), reusing cached ones, all on one pool of ``backend`` (started
    only when a trial is missing); also returns how many trials this call ran. Raises :class:`PolicyError` when a
    policy fails a trial (nothing of it is cached; the trials that finished are)."""
    batches = robot_batches(entries, tasks, spec, cache_dir, fresh)
    try:
        ran = 0
        if any(True for b in batches for _ in b.pending()):
            with closing(open_pool(backend, workers, address)) as pool:
                ran = run_batches(batches, pool, on_result=_stop_on_policy_error, progress="robot trials" if progress else None)
        return {(b.label, b.task.name): batch_results(b) for b in batches}, ran
    finally:
        close_batches(batches)


# ------------------------------------------------------------------------------------------- pose benchmark
_POSE_FIELDS = ("identity_version", "task", "task_file_sha256", "policy", "policy_options", "policy_fingerprint",
                "sensor", "sensor_noise_scale", "sensor_sha256", "split")


def pose_identity(spec: RunSpec, task: TaskSpec, model: str | None, shapes: int) -> dict:
    """What a pose benchmark's figures depend on: the run identity's fields of the policy, the task file and the
    camera clouds (not the planner, control or refinement, which it never runs), and the number of shapes."""
    full = run_identity(spec, task, model)
    return {"benchmark": "pose", **{k: full[k] for k in _POSE_FIELDS if k in full},
            "versions": {"perception": full["versions"]["perception"]}, "shapes": shapes}


def _cached_pose(path: Path, identity: dict) -> dict | None:
    try:
        entry = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None  # missing or unreadable: recompute
    ok = isinstance(entry, dict) and entry.get("identity_sha256") == identity_sha256(identity) and isinstance(entry.get("result"), dict)
    return entry["result"] if ok else None  # another identity, or the earlier layout ({"key", "result"}): recompute


def run_pose(entries: Sequence[Entry], tasks: Sequence[str], spec: RunSpec, shapes: int, data_dir: Path, cache_dir: Path,
             fresh: bool = False) -> tuple[dict[tuple[str, str], dict], int]:
    """The pose benchmark (``eval/pose_benchmark.py``, camera clouds of ``spec``'s sensor) of every row that predicts
    from clouds on every task (the oracles have no pose row); also returns how many benchmarks this call ran."""
    from .pose_benchmark import measure

    out, ran = {}, 0
    for e in entries:
        if e.spec in NO_POSE_ROW:
            continue
        for t in tasks:
            task = get_task(t)
            s, model = e.run_spec(spec, task), fingerprint(e, t)
            identity = pose_identity(s, task, model, shapes) if model else None
            path = cache_dir / f"{e.label}__{task.name}.json"
            result = None if fresh or identity is None else _cached_pose(path, identity)
            if result is None:
                print(f"pose benchmark: {e.label} on {t}", file=sys.stderr)
                result = measure(t, e.spec, shapes, data_dir, options=e.options, sensor=s.sensor,
                                 sensor_noise_scale=s.sensor_noise_scale)
                if identity is not None:
                    path.parent.mkdir(parents=True, exist_ok=True)
                    write_json_atomic(path, {"identity": identity, "identity_sha256": identity_sha256(identity), "result": result})
                ran += 1
            out[e.label, t] = result
    return out, ran
