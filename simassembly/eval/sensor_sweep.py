"""Sensor-noise curves: a policy's success against the depth sensor's noise, per task (docs/guides/evaluation.md,
"Sensor-noise curves").

A *level* is a noise scale K >= 0 on one sensor preset (``sim/sensor.py``): the trial's depth cameras
are ``get_sensor(preset, K)``, every noise magnitude of the preset times K, so K = 0 is the ideal render
and K = 1 the preset itself. Each level runs the same N seeded trials (seeds S..S+N-1) of one policy, so
a curve changes only the noise. The policy is the one under test: a learned or outside policy, which sees
only the camera clouds, or the ``oracle``, which is handed the true poses and never reads a cloud (its
curve is flat by construction: the pipeline's ceiling). The ``noisy-oracle`` is refused: its error is a
pose error, the tolerance curve's axis (``eval/sweep.py``).

What differs from the tolerance curve, and why a module of its own: the x-axis is the sensor's scale, not
a pose error; the policy is a free choice, so the store is keyed by it (its spec, options and the model's
fingerprint, e.g. the checkpoint's SHA-256) and by the sensor preset (its name and a digest of its
parameters): a retrained checkpoint or an edited preset never reuses stored trials. The store (``eval/store.py``,
keyed by ``eval/spec.run_identity`` with the scale left to the records), the batch runner (``eval/batch.py``),
the level parser, the 50% point and the Clopper-Pearson interval are shared with the tolerance sweep and
``eval/metrics.py``.

Files in the output folder, each replaced atomically whenever it changes:

* ``<task>.json``: every finished trial, records carrying their level ``scale`` (the store; a rerun continues
  from it; one of schema 1 reads through :func:`migrate_v1`);
* ``<task>.csv``: one row per finished level (n, successes, rate, 95% interval, the medians of the
  policy's pose-estimate errors, failure counts);
* ``<task>.png``: success against K with interval bars, and the estimate errors against K;
* ``summary.md``: the task x K table of successes and failure reasons.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from contextlib import closing, nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, UnknownNameError
from ..outputs import replace_atomically
from ..policies import LEARNED_NAMES, PolicyOptions, check_policy_spec, make_policy, options_tuple, policy_choices
from ..provenance import git_commit
from ..sim.sensor import DEFAULT_SENSOR, get_sensor, noisy_sensor_names, sensor_names
from ..tasks import TaskSpec, get_task
from .backends import check_backend, open_pool
from .batch import Batch, Cell, run_batches
from .metrics import success_interval
from .results import INFRASTRUCTURE_FAILURES
from .runner import TrialPool
from .spec import RunSpec, run_identity
from .store import TrialStore
from .sweep import CONFIDENCE, check_tasks, check_trials_and_seed, close, fifty_percent_point, open_sweep_store
from .trial import TrialResult

DEFAULT_POLICY = "twobytwo"
DEFAULT_OUT = Path("results/sensor_noise")
STORE_AXES = ("scale",)  # what each stored record carries beside its seed: its level K
STORE_AXES_SPEC = ("sensor_noise_scale",)  # the spec field the levels vary: not in the identity, the records carry it
REFUSED_POLICIES = {"noisy-oracle": "its error is a pose error, not the sensor's: use --pose-noise / --rotation-noise "
                                    "for that (the tolerance curve)"}
SCALE_UNIT = "x the preset's noise"


# ------------------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class SensorSweepConfig:
    """What one sensor-noise sweep asks for; validated when made (every problem a :class:`ConfigError` naming it).

    ``checkpoint_dir``: a learned policy's checkpoints are read from ``<dir>/<task>.pt`` instead of its
    shipped folder (``policies/<policy>/``), e.g. a retrained set.
    """

    tasks: tuple[str, ...]
    scales: tuple[float, ...]  # the noise scales K of the levels [-]
    policy: str = DEFAULT_POLICY
    policy_options: PolicyOptions = ()
    checkpoint_dir: Path | None = None
    sensor: str = DEFAULT_SENSOR
    outline_refinement: bool = True  # the planner's outline refinement (eval/spec.py, --outline-refinement)
    trials: int = 10
    seed: int = 0
    workers: int | None = 1  # None: the backend's default (Ray: every CPU of the cluster)
    backend: str = "local"
    address: str | None = None
    out: Path = DEFAULT_OUT

    def __post_init__(self) -> None:
        check_tasks(self.tasks)
        if not self.scales:
            raise ConfigError("--sensor-noise: give the noise scales to sweep, e.g. 0,0.5,1,2 (0 is the ideal render)")
        if any(isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k) or k < 0 for k in self.scales) \
                or len(set(self.scales)) != len(self.scales):
            raise ConfigError(f"--sensor-noise {self.scales}: scales must be distinct finite numbers >= 0")
        noisy = noisy_sensor_names()
        if self.sensor not in sensor_names():
            raise UnknownNameError("sensor (--sensor)", self.sensor, noisy)
        if get_sensor(self.sensor).is_ideal:
            raise ConfigError(f"--sensor {self.sensor}: has no noise to scale (every K gives the exact render); "
                              f"valid choices: {', '.join(noisy)}")
        if self.policy in REFUSED_POLICIES:
            raise ConfigError(f"--policy {self.policy}: {REFUSED_POLICIES[self.policy]}; valid choices: "
                              f"{', '.join(p for p in policy_choices() if p not in REFUSED_POLICIES)}, "
                              "package.module:Factory, remote://HOST:PORT")
        try:
            check_policy_spec(self.policy)
        except UnknownNameError as exc:  # the valid choices of this sweep, without the refused ones
            raise UnknownNameError(exc.kind, exc.name, [c for c in exc.choices if c not in REFUSED_POLICIES]) from None
        if self.checkpoint_dir is not None:
            if self.policy not in LEARNED_NAMES:
                raise ConfigError(f"--checkpoint-dir {self.checkpoint_dir}: only for a learned policy "
                                  f"({', '.join(LEARNED_NAMES)}), not --policy {self.policy}")
            if any(k == "checkpoint" for k, _ in self.policy_options):
                raise ConfigError("--checkpoint-dir and --policy-opt checkpoint=...: give one")
            if not Path(self.checkpoint_dir).is_dir():
                raise ConfigError(f"--checkpoint-dir {self.checkpoint_dir}: is not a folder (expected <dir>/<task>.pt)")
        if not isinstance(self.outline_refinement, bool):
            raise ConfigError(f"--outline-refinement {self.outline_refinement!r}: expected on or off")
        check_trials_and_seed(self.trials, self.seed)
        check_backend(self.backend, self.workers, self.address)

    @property
    def seeds(self) -> range:
        return range(self.seed, self.seed + self.trials)

    @property
    def levels(self) -> tuple[float, ...]:
        return tuple(sorted(self.scales))

    def options_for(self, task: str) -> PolicyOptions:
        """The policy's options for ``task``: ``--policy-opt`` plus, with ``checkpoint_dir``, its checkpoint."""
        opts = dict(self.policy_options)
        if self.checkpoint_dir is not None:
            opts["checkpoint"] = str(Path(self.checkpoint_dir) / f"{task}.pt")
        return options_tuple(opts)

    def command(self) -> str:
        """The command line that asks for this sweep."""
        parts = ["python -m simassembly.sweep", *(f"--task {t}" for t in self.tasks),
                 f"--sensor-noise {','.join(f'{k:g}' for k in self.levels)}", f"--sensor {self.sensor}",
                 f"--policy {self.policy}", *(f"--policy-opt {k}={v}" for k, v in self.policy_options)]
        if self.checkpoint_dir is not None:
            parts.append(f"--checkpoint-dir {self.checkpoint_dir}")
        if not self.outline_refinement:
            parts.append("--outline-refinement off")
        parts += [f"--trials {self.trials}", f"--seed {self.seed}", f"--out {self.out}"]
        return " ".join(parts)


def base_spec(cfg: SensorSweepConfig, task: TaskSpec) -> RunSpec:
    """The run spec every level shares: the policy under test with its options for ``task`` and the preset as
    specified (K = 1); each level's cell sets its own scale."""
    return RunSpec(task=task.name, policy=cfg.policy, policy_options=cfg.options_for(task.name), sensor=cfg.sensor,
                   sensor_noise_scale=1.0, outline_refinement=cfg.outline_refinement, split="test", seed=cfg.seed, trials=cfg.trials)


def sweep_cells(cfg: SensorSweepConfig) -> list[Cell]:
    """One cell per level: the record carries K, the spec scales the preset's noise by it."""
    return [Cell(record={"scale": k}, spec={"sensor_noise_scale": k}) for k in cfg.levels]


def migrate_v1(identity: Mapping[str, object]) -> Callable[[dict], dict]:
    """How a store of schema 1 (``{"key": {version, sweep, task, task_file_sha256, policy, policy_options,
    policy_fingerprint, sensor, sensor_sha256, perception_version, split, outline_refinement}, "trials"}``) reads as
    today's store of ``identity``. What the key recorded is compared as recorded; what it did not record is what
    that code did: no ``perception_version`` is version 1 (keys from before it), no ``outline_refinement`` where the
    refinement acts is off (keys from before it); the planner and control versions are today's (never recorded)."""

    def migrate(raw: dict) -> dict:
        key = raw.get("key")
        if not isinstance(key, dict) or key.get("version") != 1:
            raise ConfigError(f"a sweep store of an earlier layout without a version-1 'key' ({key!r}); pass --fresh")
        old = json.loads(json.dumps(identity))
        for k in ("task", "task_file_sha256", "policy", "policy_options", "policy_fingerprint", "sensor", "sensor_sha256", "split"):
            old[k] = key.get(k)
        old["versions"]["perception"] = f"v{key.get('perception_version', 1)}"
        if "outline_refinement" in identity:
            version = key.get("outline_refinement")
            old["outline_refinement"] = version is not None
            old["versions"]["refinement"] = version
        return {"identity": old, "axes": list(STORE_AXES), "trials": raw["trials"]}

    return migrate


# ------------------------------------------------------------------------------------------- trials
_ERR_FIELDS = ("t_err_mm", "r_err_deg", "pred_err_a_mm", "pred_err_a_deg", "pred_err_b_mm", "pred_err_b_deg")


@dataclass(frozen=True)
class SensorTrialRecord:
    """What the sweep keeps of one trial: its level, outcome, the final A-in-B error and the policy's
    pose-estimate errors of A and B [mm], [deg] (NaN where the trial never got there)."""

    scale: float
    seed: int
    shape_seed: int
    success: bool
    failure: str | None
    stage: str
    t_err_mm: float
    r_err_deg: float
    pred_err_a_mm: float
    pred_err_a_deg: float
    pred_err_b_mm: float
    pred_err_b_deg: float

    @staticmethod
    def from_result(scale: float, r: TrialResult) -> SensorTrialRecord:
        return SensorTrialRecord(scale, r.seed, r.shape_seed, r.success, r.failure, r.stage,
                                 *(float(getattr(r, k)) for k in _ERR_FIELDS))

    def to_json(self) -> dict:
        """The record as JSON values, errors rounded to 0.1 um / 0.0001 deg (the store is committed: kept small)."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        for k in _ERR_FIELDS:
            out[k] = round(out[k], 4) if math.isfinite(out[k]) else None
        return out

    @staticmethod
    def from_json(d: object, where: str) -> SensorTrialRecord:
        names = list(SensorTrialRecord.__dataclass_fields__)
        if not isinstance(d, dict) or set(d) != set(names):
            raise ConfigError(f"{where}: expected an object with exactly {', '.join(names)}")
        try:
            ok = (all(isinstance(d[k], int) and not isinstance(d[k], bool) and d[k] >= 0 for k in ("seed", "shape_seed"))
                  and isinstance(d["success"], bool) and (d["failure"] is None or isinstance(d["failure"], str))
                  and isinstance(d["stage"], str) and not isinstance(d["scale"], bool))
            nums = {k: float("nan") if d[k] is None else float(d[k]) for k in ("scale", *_ERR_FIELDS)}
        except (TypeError, ValueError):
            ok = False
        if not ok or d["success"] == (d["failure"] is not None) or not (math.isfinite(nums["scale"]) and nums["scale"] >= 0):
            raise ConfigError(f"{where} = {d!r}: malformed trial record")
        return SensorTrialRecord(seed=d["seed"], shape_seed=d["shape_seed"], success=d["success"], failure=d["failure"],
                                 stage=d["stage"], **nums)


def _decode(t: object, where: str) -> dict:
    return SensorTrialRecord.from_json(t, where).to_json()


def _encode(cell: Cell, r: TrialResult) -> dict:
    return SensorTrialRecord.from_result(float(cell.record["scale"]), r).to_json()


# ------------------------------------------------------------------------------------------- aggregation
@dataclass(frozen=True)
class ScaleRow:
    """One level of one task: counts, rate, its two-sided 95% Clopper-Pearson interval, the medians of the
    estimate errors [mm], [deg] (NaN without a prediction) and the failure reasons."""

    task: str
    scale: float
    n: int  # counted trials (infrastructure failures left out)
    successes: int
    n_infrastructure: int
    failures: dict[str, int]
    est_a_mm: float
    est_a_deg: float
    est_b_mm: float
    est_b_deg: float
    seeds: str

    @property
    def rate(self) -> float:
        return self.successes / self.n if self.n else float("nan")

    @property
    def ci(self) -> tuple[float, float]:
        return success_interval(self.successes, self.n, CONFIDENCE)


def _median(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.median(finite)) if finite else float("nan")


def scale_row(task: str, scale: float, records: Sequence[SensorTrialRecord], seeds: range) -> ScaleRow:
    """The row of level ``scale`` from the records of that level and ``seeds``."""
    mine = [r for r in records if r.scale == scale and r.seed in seeds]
    scored = [r for r in mine if r.failure not in INFRASTRUCTURE_FAILURES]
    return ScaleRow(task=task, scale=scale, n=len(scored), successes=sum(r.success for r in scored),
                    n_infrastructure=len(mine) - len(scored), failures=dict(Counter(r.failure for r in scored if r.failure)),
                    est_a_mm=_median([r.pred_err_a_mm for r in scored]), est_a_deg=_median([r.pred_err_a_deg for r in scored]),
                    est_b_mm=_median([r.pred_err_b_mm for r in scored]), est_b_deg=_median([r.pred_err_b_deg for r in scored]),
                    seeds=f"{seeds.start}..{seeds.stop - 1}")


def is_complete(scale: float, records: Sequence[SensorTrialRecord], seeds: range) -> bool:
    done = {r.seed for r in records if r.scale == scale and r.failure not in INFRASTRUCTURE_FAILURES}
    return all(s in done for s in seeds)


def task_rows(cfg: SensorSweepConfig, task: str, records: Sequence[SensorTrialRecord]) -> list[ScaleRow]:
    """The rows of every level whose trials have all finished, K ascending."""
    return [scale_row(task, k, records, cfg.seeds) for k in cfg.levels if is_complete(k, records, cfg.seeds)]


def half_success_scale(rows: Sequence[ScaleRow]) -> str:
    """Where success first falls below 50%, in K (``eval/sweep.fifty_percent_point``), as text."""
    c = fifty_percent_point([r.scale for r in rows], [r.rate for r in rows])
    if c.value is not None:
        return f"K = {c.value:.2f}"
    if c.status == "not reached":
        return f"not reached (> K = {rows[-1].scale:g})"
    return f"below 50% at K = {rows[0].scale:g}" if rows else c.status


CSV_FIELDS = ("task", "sensor", "scale", "n", "successes", "rate", "ci_lo", "ci_hi", "n_infrastructure",
              "est_err_a_mm_median", "est_err_a_deg_median", "est_err_b_mm_median", "est_err_b_deg_median", "seeds")


def write_csv(path: Path, sensor: str, rows: Sequence[ScaleRow]) -> None:
    """``rows`` as CSV, one ``fail_<reason>`` column per failure seen in any row."""
    reasons = sorted({k for r in rows for k in r.failures})

    def num(v: float, fmt: str) -> str:
        return "" if math.isnan(v) else format(v, fmt)

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*CSV_FIELDS, *(f"fail_{k}" for k in reasons)])
    for r in rows:
        lo, hi = r.ci
        w.writerow([r.task, sensor, f"{r.scale:g}", r.n, r.successes, num(r.rate, ".4f"), f"{lo:.4f}", f"{hi:.4f}",
                    r.n_infrastructure, num(r.est_a_mm, ".2f"), num(r.est_a_deg, ".2f"), num(r.est_b_mm, ".2f"),
                    num(r.est_b_deg, ".2f"), r.seeds, *(r.failures.get(k, 0) for k in reasons)])
    replace_atomically(path, lambda f: f.write(buf.getvalue()))


# ------------------------------------------------------------------------------------------- the sweep
@dataclass
class TaskState:
    """One task's sweep in progress: the task as read, its store (keyed by the run identity, with the policy's
    fingerprint) and whether the policy is handed the true poses."""

    spec: TaskSpec
    store: TrialStore
    uses_ground_truth: bool

    @property
    def records(self) -> list[SensorTrialRecord]:
        return [SensorTrialRecord.from_json(r, str(self.store.path)) for r in self.store.records]

    @property
    def identity(self) -> dict:
        return self.store.identity


def prepare(cfg: SensorSweepConfig, fresh: bool = False, lock: bool = True) -> dict[str, TaskState]:
    """Each task read and its policy built once (a missing checkpoint, a bad task file or an unreachable server
    is an error here, before any trial) for the fingerprint in the store's identity; the trials the store in
    ``cfg.out`` already holds (none with ``fresh``: they are discarded at the first new trial); a store of another
    identity is refused. ``lock``: each store is locked until ``eval/sweep.close``."""
    states: dict[str, TaskState] = {}
    try:
        for name in cfg.tasks:
            task = get_task(name)
            policy = make_policy(cfg.policy, task=name, options=cfg.options_for(name))
            try:
                model, oracle = policy.fingerprint, policy.uses_ground_truth
            finally:
                policy.close()
            identity = run_identity(base_spec(cfg, task), task, model, vary=STORE_AXES_SPEC)
            store = open_sweep_store(cfg.out / f"{name}.json", identity, STORE_AXES, _decode, fresh, migrate_v1(identity), lock)
            states[name] = TaskState(task, store, oracle)
    except BaseException:
        close(states)
        raise
    return states


def batches(cfg: SensorSweepConfig, states: Mapping[str, TaskState]) -> list[Batch]:
    cells = sweep_cells(cfg)
    return [Batch(s.spec, base_spec(cfg, s.spec), s.store, cells, encode=_encode, label=name) for name, s in states.items()]


def missing_trials(cfg: SensorSweepConfig, states: Mapping[str, TaskState]) -> int:
    return sum(1 for b in batches(cfg, states) for _ in b.pending())


def run_sensor_sweep(cfg: SensorSweepConfig, states: dict[str, TaskState], pool: TrialPool | None = None,
                     progress: str | None = None) -> int:
    """Run every missing trial of every task through the batch runner on ``pool`` (else one of ``cfg.backend``,
    ``cfg.workers``); returns how many ran. Each finished trial rewrites its task's store, each finished level its
    CSV and plot, and ``summary.md`` follows; an interrupt loses at most the trials in flight."""
    todo = batches(cfg, states)
    commit = git_commit(exclude=cfg.out)  # the results folder's own files do not make the code dirty
    if commit.startswith("unknown"):  # git refuses an exclude outside the checkout (an --out elsewhere)
        commit = git_commit()

    def level_done(b: Batch, cell: Cell, r: TrialResult) -> None:
        if is_complete(float(cell.record["scale"]), states[b.label].records, cfg.seeds):
            write_outputs(cfg, states, b.label, commit)

    ran = 0
    if any(True for b in todo for _ in b.pending()):
        with closing(open_pool(cfg.backend, cfg.workers, cfg.address)) if pool is None else nullcontext(pool) as p:
            ran = run_batches(todo, p, on_result=level_done, progress=progress)
    for name in states:
        write_outputs(cfg, states, name, commit)
    return ran


def write_outputs(cfg: SensorSweepConfig, states: dict[str, TaskState], name: str, commit: str = "") -> None:
    """``<task>.csv`` and ``<task>.png`` from the finished levels, then ``summary.md`` over every task (``commit``:
    the code that ran, :func:`provenance.git_commit`)."""
    state = states[name]
    rows = task_rows(cfg, name, state.records)
    write_csv(cfg.out / f"{name}.csv", cfg.sensor, rows)
    plot_task(cfg.out / f"{name}.png", cfg, state, rows)
    per_task = {n: (task_rows(cfg, n, s.records), s) for n, s in states.items()}
    replace_atomically(cfg.out / "summary.md", lambda f: f.write(summary_markdown(cfg, per_task, commit)))


# ------------------------------------------------------------------------------------------- plot and summary
def _fingerprint_text(state: TaskState) -> str:
    fp = state.identity["policy_fingerprint"]
    return f"fingerprint {fp[:12]}" if fp else "no fingerprint"


def plot_task(path: Path, cfg: SensorSweepConfig, state: TaskState, rows: Sequence[ScaleRow]) -> None:
    """Success [%] against K with 95% interval bars; beside it the medians of the policy's estimate errors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, err) = plt.subplots(1, 2, figsize=(10.8, 5.0), dpi=100)
    x = np.array([r.scale for r in rows])
    y = np.array([100.0 * r.rate for r in rows])
    lo = np.array([100.0 * r.ci[0] for r in rows])
    hi = np.array([100.0 * r.ci[1] for r in rows])
    ax.axhline(50.0, color="0.75", lw=0.8, zorder=0)
    ax.axvline(1.0, color="0.45", ls="-.", lw=1.0, label=f"K = 1: {cfg.sensor} as specified")
    if len(rows):
        ax.errorbar(x, y, yerr=[y - lo, hi - y], fmt="o-", color="tab:blue", capsize=3, lw=1.5, ms=4,
                    label=f"success, 95% CI ({cfg.trials} trials per level)")
    if len(rows) < len(cfg.levels):
        ax.plot([], [], ls="none", label=f"{len(cfg.levels) - len(rows)} of {len(cfg.levels)} levels not finished")
    top = max([*cfg.levels, 1.0])
    for a in (ax, err):
        a.set_xlim(-0.04 * top, 1.06 * top)
        a.set_xlabel(f"sensor noise scale K ({SCALE_UNIT}; 0 = ideal render)")
        a.grid(alpha=0.3)
    ax.set_ylim(-3, 103)
    ax.set_ylabel("success [%]")
    below = {"fontsize": 7.5, "loc": "upper center", "bbox_to_anchor": (0.5, -0.14), "ncol": 2, "frameon": False}
    ax.legend(**below)  # below the panel: a curve may run anywhere inside it
    for attr, label, color in (("est_a_mm", "A", "tab:green"), ("est_b_mm", "B", "tab:purple")):
        v = np.array([getattr(r, attr) for r in rows])
        if len(v) and np.isfinite(v).any():
            err.plot(x, v, "o-", color=color, ms=4, label=f"{label}'s estimate, median translation error")
    err.set_ylabel("pose-estimate error [mm]")
    finite = [v for r in rows for v in (r.est_a_mm, r.est_b_mm) if math.isfinite(v)]
    err.set_ylim(0, 1.1 * max([*finite, 1.0]))
    if err.get_legend_handles_labels()[0]:
        err.legend(**below)
    oracle = "; the oracle reads the true poses, not the clouds" if state.uses_ground_truth else ""
    fig.suptitle(f"{state.spec.name}: {cfg.policy} ({_fingerprint_text(state)}) against the {cfg.sensor} sensor's noise{oracle}\n"
                 f"seeds {cfg.seed}..{cfg.seed + cfg.trials - 1} at every level", fontsize=9.5)
    fig.tight_layout()
    replace_atomically(path, lambda f: fig.savefig(f, format="png"), binary=True)
    plt.close(fig)


def _failures_text(failures: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(failures.items(), key=lambda kv: (-kv[1], kv[0]))) or "-"


def summary_markdown(cfg: SensorSweepConfig, per_task: dict[str, tuple[list[ScaleRow], TaskState]], commit: str = "") -> str:
    levels = cfg.levels
    lines = ["# Sensor-noise curves", "", f"`{cfg.command()}`", "", *([f"Code: {commit}.", ""] if commit else []),
             f"Each level: {cfg.trials} trials (seeds {cfg.seed}..{cfg.seed + cfg.trials - 1}, the same at every level) of "
             f"`{cfg.policy}` with the depth cameras of `get_sensor('{cfg.sensor}', K)`: every noise magnitude of the "
             f"`{cfg.sensor}` preset times K (K = 0: the ideal render, K = 1: the preset). Cells: successes / counted trials "
             "(policy errors are not counted and run again); the interval is the two-sided 95% Clopper-Pearson one "
             "(`<task>.csv`).", "",
             "| task | " + " | ".join(f"K = {k:g}" for k in levels) + " | success < 50% from | policy model |",
             "|---|" + "---|" * len(levels) + "---|---|"]
    for name, (rows, state) in per_task.items():
        by_k = {r.scale: r for r in rows}
        cells = [f"{by_k[k].successes}/{by_k[k].n}" if k in by_k else "not run" for k in levels]
        lines.append(f"| {name} | {' | '.join(cells)} | {half_success_scale(rows) if rows else 'no level'} | "
                     f"{_fingerprint_text(state)} |")
    lines += ["", "Per level: the interval, the failure reasons (counts) and the medians of the policy's pose-estimate "
              "errors of A and B (translation at the object's centre [mm] / rotation modulo its symmetry [deg]).", "",
              "| task | K | successes / trials | 95% CI | failures | A's estimate error | B's estimate error |",
              "|---|---|---|---|---|---|---|"]
    for name, (rows, _) in per_task.items():
        for r in rows:
            lo, hi = r.ci
            est = [f"{a:.1f} mm / {b:.1f} deg" if math.isfinite(a) else "n/a"
                   for a, b in ((r.est_a_mm, r.est_a_deg), (r.est_b_mm, r.est_b_deg))]
            infra = f" (+{r.n_infrastructure} policy errors)" if r.n_infrastructure else ""
            lines.append(f"| {name} | {r.scale:g} | {r.successes}/{r.n}{infra} | {100 * lo:.0f}-{100 * hi:.0f}% | "
                         f"{_failures_text(r.failures)} | {est[0]} | {est[1]} |")
    notes = []
    if any(s.uses_ground_truth for _, s in per_task.values()):
        notes.append(f"- `{cfg.policy}` is handed the true poses and never reads the camera clouds: its curve is flat by "
                     "construction (the pipeline's ceiling), not a measure of robustness to the sensor.")
    if any(not s.uses_ground_truth and s.identity["policy_fingerprint"] is None for _, s in per_task.values()):
        notes.append(f"- `{cfg.policy}` reports no fingerprint: the store cannot tell two of its models apart; "
                     "use a fresh --out for another model.")
    refined = [name for name, (_, s) in per_task.items() if s.identity.get("outline_refinement")]
    if refined:
        notes.append(f"- The planner's outline refinement (docs/design.md, \"Estimate refinement\") acts on {', '.join(refined)}: "
                     "the estimate errors above are the policy's own, before it turns A.")
    if notes:
        lines += ["", *notes]
    return "\n".join(lines) + "\n"
