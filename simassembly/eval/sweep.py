"""Tolerance curves: success against a controlled pose error, per task (docs/guides/evaluation.md, "Tolerance curves").

A *level* is one error size on one axis: a translation of ``level`` mm (rotation 0) or a rotation of
``level`` degrees (translation 0). Each level runs the same N seeded trials (seeds S..S+N-1) of the
``noisy-oracle`` with ``noise_on=b``: A's estimate is exact, so the grasp is the oracle's, and B's
estimate is moved so that A's planned placement relative to B is off by exactly the level at A's centre
(``policies/oracle.py``). The x-axis is therefore the A-in-B pose error that the success check reads,
as delivered by a rigid grasp; the rotation is about a uniformly random axis, so for an A with a
continuous symmetry axis (cup, flower) part of it is a turn about that axis, which is no error at all:
each rotation row also gives the median error the check reads, modulo A's symmetry.

The learned policy's comparable figure (:func:`learned_relative_errors`) is the same quantity for its
own estimates of both objects on the pose benchmark's held-out camera clouds (``eval/pose_benchmark.py``):
the pose A would reach relative to B if the arm picked and placed A exactly as planned from the two
estimates, ``T_b_a = inv(T_world_b) @ T_world_b_est @ inv(T_world_a_est) @ T_world_a``, read at A's
centre and modulo A's symmetry.

Files in the output folder, each replaced atomically (temp file, fsync, rename) whenever it changes:

* ``<task>.json``: every finished trial, a trial store (``eval/store.py``) keyed by the run identity
  (``eval/spec.py``: the noisy oracle with ``noise_on=b``, the exact render, the task file, the pipeline's versions)
  whose records carry their level (``mm``, ``deg``); a rerun continues from it, a store of another identity is
  refused, and a store of schema 1 (its ``key`` beside the trials) reads through :func:`migrate_v1`;
* ``<task>.csv``: one row per finished level (n, successes, rate, Clopper-Pearson 95% interval,
  failure counts), rewritten after each level;
* ``<task>.png``: the curves with interval bars, the 50% points, the check's limits and the learned
  policy's median and 90th-percentile error;
* ``summary.md``: per task, the 50% points and the learned policy's errors.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from contextlib import closing, nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SimAssemblyError, UnknownNameError
from ..geometry import invert_pose, relative_pose_error
from ..outputs import replace_atomically
from ..policies import make_policy, options_tuple
from ..tasks import TaskSpec, get_task, known_task_names
from .backends import check_backend, open_pool
from .batch import Batch, Cell, run_batches
from .metrics import aligned_truth, success_interval
from .pose_benchmark import held_out_data
from .results import INFRASTRUCTURE_FAILURES
from .runner import TrialPool
from .spec import RunSpec, run_identity
from .store import TrialStore
from .trial import TrialResult

POLICY = "noisy-oracle"
NOISE_ON = "b"  # B's estimate gets the error: the grasp stays exact (see the module docstring)
LEARNED_POLICY = "twobytwo"
AXES = ("translation", "rotation")
UNITS = {"translation": "mm", "rotation": "deg"}
CONFIDENCE = 0.95
DEFAULT_OUT = Path("results/tolerance")
STORE_AXES = ("mm", "deg")  # what each stored record carries beside its seed: its condition


# ------------------------------------------------------------------------------------------- config
def parse_levels(text: str, flag: str, unit: str | None = None) -> tuple[float, ...]:
    """``"0,2,5"`` -> (0.0, 2.0, 5.0): finite, >= 0, distinct; a ConfigError names the bad value, ``flag`` and
    ``unit`` (default: mm for --pose-noise, deg otherwise)."""
    unit = unit or ("mm" if "pose" in flag else "deg")
    parts = [p.strip() for p in str(text).split(",")]
    out: list[float] = []
    for p in parts:
        try:
            v = float(p)
        except ValueError:
            raise ConfigError(f"{flag} {text!r}: {p!r} is not a number; expected comma-separated levels >= 0 [{unit}], "
                              "e.g. 0,2,5,10,20") from None
        if not math.isfinite(v) or v < 0:
            raise ConfigError(f"{flag} {text!r}: level {p!r} must be a finite number >= 0 [{unit}]")
        if v in out:
            raise ConfigError(f"{flag} {text!r}: level {p!r} is given twice")
        out.append(v)
    return tuple(sorted(out))


def check_tasks(tasks: Sequence[str]) -> None:
    """At least one task, each known (a task file read by path counts by its name) and named once; a ConfigError
    names the bad one and the valid choices."""
    known = known_task_names()
    if not tasks:
        raise ConfigError(f"--task: give at least one; valid choices: {', '.join(known)}")
    for t in tasks:
        if t not in known:
            raise UnknownNameError("task", t, known)
    dup = [t for t in tasks if list(tasks).count(t) > 1]
    if dup:
        raise ConfigError(f"--task {dup[0]}: given twice")


def check_trials_and_seed(trials: object, seed: object) -> None:
    """``trials`` an integer >= 1 and ``seed`` one >= 0 (booleans are not integers here)."""
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ConfigError(f"--trials {trials!r}: must be an integer >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"--seed {seed!r}: must be an integer >= 0")


@dataclass(frozen=True)
class SweepConfig:
    """What one sweep asks for; validated when made (every problem a :class:`ConfigError` naming it)."""

    tasks: tuple[str, ...]
    translation_mm: tuple[float, ...] = ()  # levels of the translation axis [mm]
    rotation_deg: tuple[float, ...] = ()  # levels of the rotation axis [deg]
    trials: int = 20
    seed: int = 0
    workers: int | None = 1  # None: the backend's default (Ray: every CPU of the cluster)
    backend: str = "local"  # where trials run (eval/backends.py)
    address: str | None = None  # --backend ray: the cluster to join
    out: Path = DEFAULT_OUT
    data_dir: Path = Path("data")  # the pose benchmark's test data (built there when missing)
    shapes: int = 20  # test shapes for the learned policy's errors

    def __post_init__(self) -> None:
        check_tasks(self.tasks)
        if not self.translation_mm and not self.rotation_deg:
            raise ConfigError("give --pose-noise and/or --rotation-noise: the error levels to sweep, e.g. --pose-noise 0,2,5,10,20")
        for name, levels in (("--pose-noise", self.translation_mm), ("--rotation-noise", self.rotation_deg)):
            if any(not math.isfinite(v) or v < 0 for v in levels) or len(set(levels)) != len(levels):
                raise ConfigError(f"{name} {levels}: levels must be distinct finite numbers >= 0")
        check_trials_and_seed(self.trials, self.seed)
        check_backend(self.backend, self.workers, self.address)
        if self.shapes < 1:
            raise ConfigError(f"--shapes {self.shapes}: must be >= 1")

    @property
    def seeds(self) -> range:
        return range(self.seed, self.seed + self.trials)

    def axis_levels(self, axis: str) -> tuple[float, ...]:
        """The levels of ``axis`` on its curve: the error-free condition (level 0) anchors both curves when it is run."""
        own = self.translation_mm if axis == "translation" else self.rotation_deg
        if own and 0.0 in self.translation_mm + self.rotation_deg and 0.0 not in own:
            own = (0.0, *own)
        return own

    def conditions(self) -> list[Condition]:
        """Every distinct (mm, deg) error to run, the error-free one once."""
        out = {Condition(mm, 0.0) for mm in self.translation_mm} | {Condition(0.0, deg) for deg in self.rotation_deg}
        return sorted(out)

    def command(self) -> str:
        """The command line that asks for this sweep."""
        def levels(v: tuple[float, ...]) -> str:
            return ",".join(f"{x:g}" for x in v)

        parts = ["python -m simassembly.sweep", *(f"--task {t}" for t in self.tasks)]
        if self.translation_mm:
            parts.append(f"--pose-noise {levels(self.translation_mm)}")
        if self.rotation_deg:
            parts.append(f"--rotation-noise {levels(self.rotation_deg)}")
        parts += [f"--trials {self.trials}", f"--seed {self.seed}", f"--out {self.out}"]
        return " ".join(parts)


@dataclass(frozen=True, order=True)
class Condition:
    """One error size: ``mm`` of translation and ``deg`` of rotation of A relative to B (one of them 0)."""

    mm: float
    deg: float

    @property
    def pose_noise(self) -> str:
        """The noisy oracle's ``pose_noise=MM,DEG`` option."""
        return f"{self.mm:g},{self.deg:g}"

    @staticmethod
    def of(axis: str, level: float) -> Condition:
        return Condition(level, 0.0) if axis == "translation" else Condition(0.0, level)


def policy_options(cond: Condition) -> tuple[tuple[str, str], ...]:
    return options_tuple({"pose_noise": cond.pose_noise, "noise_on": NOISE_ON})


# ------------------------------------------------------------------------------------------- statistics
@dataclass(frozen=True)
class Crossing:
    """Where a curve falls through 50% success: ``value`` in the axis's unit, or None with ``status`` saying why."""

    value: float | None
    status: str  # "interpolated", "not reached" (never below 50%), "below the lowest level", "no levels"

    def text(self, unit: str, levels: Sequence[float] = ()) -> str:
        if self.value is not None:
            return f"{self.value:.1f} {unit}"
        if self.status == "not reached" and levels:
            return f"not reached (> {max(levels):g} {unit})"
        if self.status == "below the lowest level" and levels:
            return f"< {min(levels):g} {unit} (below 50% at the lowest level)"
        return self.status


def fifty_percent_point(levels: Sequence[float], rates: Sequence[float]) -> Crossing:
    """The error at which success first falls below 50%, linear between the two levels that bracket it.

    ``levels`` ascending. A curve that starts below 50% gives "below the lowest level"; one that never
    falls below 50% "not reached". For a curve that rises again after falling, the first fall counts.
    """
    if len(levels) != len(rates):
        raise ValueError(f"{len(levels)} levels but {len(rates)} rates")
    if not levels:
        return Crossing(None, "no levels")
    if list(levels) != sorted(levels):
        raise ValueError(f"levels {list(levels)} are not ascending")
    if rates[0] < 0.5:
        return Crossing(None, "below the lowest level")
    for i in range(1, len(levels)):
        if rates[i] < 0.5:
            x0, x1, r0, r1 = levels[i - 1], levels[i], rates[i - 1], rates[i]
            return Crossing(x0 + (r0 - 0.5) / (r0 - r1) * (x1 - x0), "interpolated")
    return Crossing(None, "not reached")


# ------------------------------------------------------------------------------------------- trials
@dataclass(frozen=True)
class TrialRecord:
    """What the sweep keeps of one trial: its condition, outcome and the errors the check read [mm], [deg]."""

    mm: float
    deg: float
    seed: int
    shape_seed: int
    success: bool
    failure: str | None
    stage: str
    rot_err_deg: float  # the placement's planned A-in-B rotation error modulo A's symmetry (see from_result)
    t_err_mm: float  # final A-in-B error after settling
    r_err_deg: float

    @property
    def condition(self) -> Condition:
        return Condition(self.mm, self.deg)

    @staticmethod
    def from_result(cond: Condition, r: TrialResult) -> TrialRecord:
        # noise_on=b leaves A exact, so the planned A-in-B rotation error is B's estimate's error, which the trial
        # takes modulo B's symmetry: A's too in every family here (families/*.py give both parts one group)
        return TrialRecord(cond.mm, cond.deg, r.seed, r.shape_seed, r.success, r.failure, r.stage,
                           float(r.pred_err_b_deg), float(r.t_err_mm), float(r.r_err_deg))

    def to_json(self) -> dict:
        """The record as JSON values; the measured errors rounded to 0.1 um / 0.0001 deg (the store is committed:
        kept small), the levels exact (they key the record)."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        for k in ("rot_err_deg", "t_err_mm", "r_err_deg"):
            if math.isfinite(out[k]):
                out[k] = round(out[k], 4)
        return out

    @staticmethod
    def from_json(d: object, where: str) -> TrialRecord:
        names = list(TrialRecord.__dataclass_fields__)
        if not isinstance(d, dict) or set(d) != set(names):
            raise ConfigError(f"{where}: expected an object with exactly {', '.join(names)}")
        try:
            ok = (all(isinstance(d[k], int) and not isinstance(d[k], bool) and d[k] >= 0 for k in ("seed", "shape_seed"))
                  and isinstance(d["success"], bool)
                  and (d["failure"] is None or isinstance(d["failure"], str)) and isinstance(d["stage"], str))
            nums = {k: float("nan") if d[k] is None else float(d[k]) for k in ("mm", "deg", "rot_err_deg", "t_err_mm", "r_err_deg")}
        except (TypeError, ValueError):
            ok = False
        if not ok or d["success"] == (d["failure"] is not None) or not math.isfinite(nums["mm"] + nums["deg"]):
            raise ConfigError(f"{where} = {d!r}: malformed trial record")
        return TrialRecord(seed=d["seed"], shape_seed=d["shape_seed"], success=d["success"], failure=d["failure"],
                           stage=d["stage"], **nums)


# ------------------------------------------------------------------------------------------- the store
def open_sweep_store(path: Path, identity: dict, axes: Sequence[str], decode: Callable[[object, str], dict], fresh: bool,
                     migrate_v1: Callable[[dict], dict], lock: bool = True) -> TrialStore:
    """One task's trial store of either sweep (``eval/store.py``; another identity is refused: pass --fresh); its
    policy errors are left out of it: they run again."""
    store = TrialStore.open(path, identity, axes, decode=decode, fresh=fresh, migrate_v1=migrate_v1, lock=lock)
    store.discard(lambda r: r["failure"] not in INFRASTRUCTURE_FAILURES)
    return store


def base_spec(cfg: SweepConfig, task: TaskSpec) -> RunSpec:
    """The run spec every level shares: the noisy oracle with the error on B, scanning nothing (it is handed the true
    poses), so its sensor is the exact render, set here so that no level's outcome depends on the shared default."""
    return RunSpec(task=task.name, policy=POLICY, policy_options=(("noise_on", NOISE_ON),), sensor="ideal", split="test",
                   seed=cfg.seed, trials=cfg.trials)


def sweep_cells(cfg: SweepConfig) -> list[Cell]:
    """One cell per error condition: the record carries the level, the spec adds the noisy oracle's pose_noise."""
    return [Cell(record={"mm": c.mm, "deg": c.deg}, spec={"policy_options": policy_options(c)}) for c in cfg.conditions()]


def _decode(t: object, where: str) -> dict:
    return TrialRecord.from_json(t, where).to_json()


def _encode(cell: Cell, r: TrialResult) -> dict:
    return TrialRecord.from_result(Condition(**cell.record), r).to_json()


def migrate_v1(identity: Mapping[str, object]) -> Callable[[dict], dict]:
    """How a store of schema 1 (``{"key": {version, task, task_file_sha256, policy, noise_on, split}, "trials"}``) reads
    as today's store of ``identity``: what the key recorded is compared as recorded; what it did not record is what
    that code did: the exact render (the noisy oracle never scans), no fingerprint (the builtin policy reports
    none), the outline refinement as today (it never acts without a cloud), and today's pipeline versions."""

    def migrate(raw: dict) -> dict:
        key = raw.get("key")
        if not isinstance(key, dict) or key.get("version") != 1:
            raise ConfigError(f"a sweep store of an earlier layout without a version-1 'key' ({key!r}); pass --fresh")
        old = json.loads(json.dumps(identity))
        for k in ("task", "task_file_sha256", "policy", "split"):
            old[k] = key.get(k)
        old["policy_options"] = [["noise_on", key.get("noise_on")]]
        if "sweep" in key:  # a sensor sweep's store (eval/sensor_sweep.py): refused, naming it
            old["sweep"] = key["sweep"]
        return {"identity": old, "axes": list(STORE_AXES), "trials": raw["trials"]}

    return migrate


# ------------------------------------------------------------------------------------------- aggregation
@dataclass(frozen=True)
class LevelRow:
    """One level of one axis: counts, rate and its two-sided 95% Clopper-Pearson interval."""

    task: str
    axis: str
    level: float
    n: int  # counted trials (infrastructure failures left out)
    successes: int
    n_infrastructure: int
    failures: dict[str, int]
    rot_err_median_deg: float  # median A-in-B rotation error the check read (modulo A's symmetry)
    seeds: str

    @property
    def rate(self) -> float:
        return self.successes / self.n if self.n else float("nan")

    @property
    def ci(self) -> tuple[float, float]:
        """Two-sided 95% Clopper-Pearson interval (``eval/metrics.py``)."""
        return success_interval(self.successes, self.n, CONFIDENCE)


def level_row(task: str, axis: str, level: float, records: Sequence[TrialRecord], seeds: range) -> LevelRow:
    """The row of ``axis`` at ``level`` from the records of its condition and ``seeds``."""
    cond = Condition.of(axis, level)
    mine = [r for r in records if r.condition == cond and r.seed in seeds]
    scored = [r for r in mine if r.failure not in INFRASTRUCTURE_FAILURES]
    rot = [r.rot_err_deg for r in scored if math.isfinite(r.rot_err_deg)]
    return LevelRow(task=task, axis=axis, level=level, n=len(scored), successes=sum(r.success for r in scored),
                    n_infrastructure=len(mine) - len(scored), failures=dict(Counter(r.failure for r in scored if r.failure)),
                    rot_err_median_deg=float(np.median(rot)) if rot else float("nan"),
                    seeds=f"{seeds.start}..{seeds.stop - 1}")


def is_complete(cond: Condition, records: Sequence[TrialRecord], seeds: range) -> bool:
    done = {r.seed for r in records if r.condition == cond and r.failure not in INFRASTRUCTURE_FAILURES}
    return all(s in done for s in seeds)


def task_rows(cfg: SweepConfig, task: str, records: Sequence[TrialRecord]) -> list[LevelRow]:
    """The rows of every level of every axis whose trials have all finished."""
    rows = []
    for axis in AXES:
        for level in cfg.axis_levels(axis):
            if is_complete(Condition.of(axis, level), records, cfg.seeds):
                rows.append(level_row(task, axis, level, records, cfg.seeds))
    return rows


def crossing(rows: Sequence[LevelRow], axis: str) -> Crossing:
    mine = sorted((r for r in rows if r.axis == axis), key=lambda r: r.level)
    return fifty_percent_point([r.level for r in mine], [r.rate for r in mine])


CSV_FIELDS = ("task", "axis", "level", "unit", "pose_noise", "n", "successes", "rate", "ci_lo", "ci_hi",
              "n_infrastructure", "rot_err_median_deg", "seeds")


def write_csv(path: Path, rows: Sequence[LevelRow]) -> None:
    """``rows`` as CSV, one ``fail_<reason>`` column per failure seen in any row."""
    reasons = sorted({k for r in rows for k in r.failures})
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*CSV_FIELDS, *(f"fail_{k}" for k in reasons)])
    for r in rows:
        lo, hi = r.ci
        w.writerow([r.task, r.axis, f"{r.level:g}", UNITS[r.axis], Condition.of(r.axis, r.level).pose_noise, r.n, r.successes,
                    f"{r.rate:.4f}", f"{lo:.4f}", f"{hi:.4f}", r.n_infrastructure,
                    "" if math.isnan(r.rot_err_median_deg) else f"{r.rot_err_median_deg:.2f}", r.seeds,
                    *(r.failures.get(k, 0) for k in reasons)])
    replace_atomically(path, lambda f: f.write(buf.getvalue()))


# ------------------------------------------------------------------------------------------- the learned policy
@dataclass(frozen=True)
class LearnedErrors:
    """A learned policy's A-in-B placement errors on held-out shapes: per sample [mm], [deg]; or why there are none."""

    policy: str
    t_mm: tuple[float, ...] = ()
    r_deg: tuple[float, ...] = ()
    b_t_mm: tuple[float, ...] = ()  # the same with A's estimate replaced by the truth: B's share, which no grasp absorbs
    b_r_deg: tuple[float, ...] = ()
    axial_mm: tuple[float, ...] = ()  # t_mm's component along A's insertion axis, and the rest
    lateral_mm: tuple[float, ...] = ()
    note: str = ""  # why there are no errors (e.g. no checkpoint for the task)

    @property
    def available(self) -> bool:
        return bool(self.t_mm)

    def median(self, axis: str, b_only: bool = False) -> float:
        return float(np.median(self._values(axis, b_only)))

    def p90(self, axis: str, b_only: bool = False) -> float:
        return float(np.percentile(self._values(axis, b_only), 90))

    def _values(self, axis: str, b_only: bool) -> np.ndarray:
        if b_only:
            return np.asarray(self.b_t_mm if axis == "translation" else self.b_r_deg)
        return np.asarray(self.t_mm if axis == "translation" else self.r_deg)


def placement_error(M_pred_a: np.ndarray, M_pred_b: np.ndarray, M_true_a: np.ndarray, M_true_b: np.ndarray,
                    pair) -> tuple[float, float]:
    """The A-in-B error [m], [rad] that a rigid pick-and-place from the estimates ``M_pred_*`` delivers.

    Each ``M = T_canonical_observed``. A grasped at its true pose and placed where the estimates say it
    belongs ends at ``T_b_a = inv(T_world_b) @ T_world_b_est @ inv(T_world_a_est) @ T_world_a`` relative to B,
    read like the success check: at A's centre, rotation modulo A's symmetry. The truths are first aligned to
    the predictions over each part's symmetry group (``eval/metrics.py``).
    """
    return relative_pose_error(placed_pose(M_pred_a, M_pred_b, M_true_a, M_true_b, pair), np.eye(4), pair.symmetry_a,
                               pair.a.mesh.bounds.mean(0))


def placed_pose(M_pred_a: np.ndarray, M_pred_b: np.ndarray, M_true_a: np.ndarray, M_true_b: np.ndarray, pair) -> np.ndarray:
    """``T_b_a`` of :func:`placement_error`: A's pose in B's canonical frame after a rigid pick-and-place (identity = assembled)."""
    Mt_a = aligned_truth(M_pred_a, M_true_a, pair.symmetry_a)
    Mt_b = aligned_truth(M_pred_b, M_true_b, pair.symmetry_b)
    return Mt_b @ invert_pose(M_pred_b) @ M_pred_a @ invert_pose(Mt_a)


def learned_relative_errors(task_name: str, shapes: int, data_dir: Path, policy_name: str = LEARNED_POLICY) -> LearnedErrors:
    """:func:`placement_error` of ``policy_name`` on the pose benchmark's camera clouds of ``shapes`` test shapes.

    These are the clouds the robot's cameras see in a trial scene (``eval/datasets.py``), A and B of one
    scene per sample. A task without a checkpoint gives no errors and a note saying so.
    """
    task = get_task(task_name)
    try:
        policy = make_policy(policy_name, task=task.name)
    except SimAssemblyError as exc:
        return LearnedErrors(policy_name, note=f"no {policy_name} errors: {exc}")
    try:
        data = held_out_data(task.name, shapes, data_dir)
        both, b_only, axial, lateral = [], [], [], []
        for i, shape_seed in enumerate(data["shape_seed"]):
            pred = policy.predict(data["cam_cloud_a"][i].astype(np.float64), data["cam_cloud_b"][i].astype(np.float64))
            pair, M_a, M_b = task.make_pair(int(shape_seed)), data["cam_m_a"][i], data["cam_m_b"][i]
            both.append(placement_error(pred.m_a, pred.m_b, M_a, M_b, pair))
            b_only.append(placement_error(M_a, pred.m_b, M_a, M_b, pair))
            T_b_a, c = placed_pose(pred.m_a, pred.m_b, M_a, M_b, pair), pair.a.mesh.bounds.mean(0)
            shift = T_b_a[:3, :3] @ c + T_b_a[:3, 3] - c  # A's centre displacement in B's frame [m]
            along = float(shift @ np.asarray(pair.insertion_axis, float))
            axial.append(1000.0 * abs(along))
            lateral.append(1000.0 * float(np.sqrt(max(shift @ shift - along**2, 0.0))))
    finally:
        policy.close()

    def mm_deg(errs: list[tuple[float, float]]) -> tuple[tuple[float, ...], tuple[float, ...]]:
        return tuple(1000.0 * t for t, _ in errs), tuple(math.degrees(r) for _, r in errs)

    (t_mm, r_deg), (b_t_mm, b_r_deg) = mm_deg(both), mm_deg(b_only)
    return LearnedErrors(policy_name, t_mm, r_deg, b_t_mm, b_r_deg, tuple(axial), tuple(lateral))


# ------------------------------------------------------------------------------------------- plot and summary
def plot_task(path: Path, task: TaskSpec, cfg: SweepConfig, rows: Sequence[LevelRow], learned: LearnedErrors) -> None:
    """One panel per swept axis: success [%] with 95% interval bars, the 50% point, the check's limit and the
    learned policy's median and 90th-percentile error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes = [a for a in AXES if cfg.axis_levels(a)]
    fig, panels = plt.subplots(1, len(axes), figsize=(5.4 * len(axes), 5.0), dpi=110, squeeze=False)
    limits = {"translation": 1000.0 * task.success.max_translation, "rotation": math.degrees(task.success.max_rotation)}
    what = {"translation": "translation error of A in B [mm]", "rotation": "rotation error of A in B [deg] (random axis)"}
    for ax, axis in zip(panels[0], axes, strict=True):
        mine = sorted((r for r in rows if r.axis == axis), key=lambda r: r.level)
        unit = UNITS[axis]
        levels = cfg.axis_levels(axis)
        x = np.array([r.level for r in mine])
        y = np.array([100.0 * r.rate for r in mine])
        lo = np.array([100.0 * r.ci[0] for r in mine])
        hi = np.array([100.0 * r.ci[1] for r in mine])
        ax.axhline(50.0, color="0.75", lw=0.8, zorder=0)
        ax.axvline(limits[axis], color="0.45", ls="-.", lw=1.0, label=f"check's limit {limits[axis]:g} {unit}")
        if learned.available:
            ax.axvline(learned.median(axis), color="tab:orange", lw=1.6,
                       label=f"{learned.policy} median {learned.median(axis):.1f} {unit}")
            ax.axvline(learned.p90(axis), color="tab:orange", ls="--", lw=1.2,
                       label=f"{learned.policy} 90th pct {learned.p90(axis):.1f} {unit}")
        if len(mine):
            ax.errorbar(x, y, yerr=[y - lo, hi - y], fmt="o-", color="tab:blue", capsize=3, lw=1.5, ms=4,
                        label=f"success, 95% CI ({cfg.trials} trials per level)")
        c = crossing(mine, axis)
        if c.value is not None:
            ax.plot([c.value], [50.0], marker="D", color="tab:red", ms=7, ls="none", zorder=5,
                    label=f"50% at {c.value:.1f} {unit}")
        else:
            ax.plot([], [], ls="none", label=f"50%: {c.text(unit, [r.level for r in mine])}")
        if len(mine) < len(levels):
            ax.plot([], [], ls="none", label=f"{len(levels) - len(mine)} of {len(levels)} levels not finished")
        top = max([*levels, limits[axis], *([learned.p90(axis)] if learned.available else [])])
        ax.set_xlim(-0.03 * top, 1.05 * top)
        ax.set_ylim(-3, 103)
        ax.set_xlabel(what[axis])
        ax.set_ylabel("success [%]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    note = "" if learned.available else f"\nno {learned.policy} errors to mark (summary.md says why)"
    fig.suptitle(f"{task.name}: success vs the error of A's placement relative to B\n"
                 f"noisy oracle, error on B's estimate, seeds {cfg.seed}..{cfg.seed + cfg.trials - 1} at every level{note}",
                 fontsize=9.5)
    fig.tight_layout()
    replace_atomically(path, lambda f: fig.savefig(f, format="png"), binary=True)
    plt.close(fig)


def summary_markdown(cfg: SweepConfig, per_task: dict[str, tuple[list[LevelRow], LearnedErrors]]) -> str:
    lines = ["# Tolerance curves", "",
             f"`{cfg.command()}`", "",
             f"Each level: {cfg.trials} trials (seeds {cfg.seed}..{cfg.seed + cfg.trials - 1}, the same at every level) of the "
             f"`{POLICY}` policy with `noise_on={NOISE_ON}`: A's estimate is exact, B's is moved so that A's placement relative "
             "to B is off by exactly the level at A's centre (translation in a random direction, or rotation about a random "
             "axis). The 50% point is interpolated linearly between the two levels that bracket 50% success. "
             f"The learned error is `{LEARNED_POLICY}`'s A-in-B placement error from its estimates of both objects on the pose "
             "benchmark's camera clouds (held-out test shapes), read like the success check (at A's centre, rotation "
             "modulo A's symmetry). Intervals: two-sided 95% Clopper-Pearson; see `<task>.csv`.", "",
             f"| task | 50% point [mm] | 50% point [deg] | {LEARNED_POLICY} median / 90th pct [mm] | "
             f"{LEARNED_POLICY} median / 90th pct [deg] | of which B's estimate alone, median [mm / deg] | "
             "check's limits [mm / deg] |",
             "|---|---|---|---|---|---|---|"]
    for name, (rows, learned) in per_task.items():
        task = get_task(name)
        cells = []
        for axis in AXES:
            levels = [r.level for r in rows if r.axis == axis]
            cells.append(crossing(rows, axis).text(UNITS[axis], levels) if cfg.axis_levels(axis) else "not swept")
        if learned.available:
            err = [f"{learned.median(a):.1f} / {learned.p90(a):.1f}" for a in AXES]
            err.append(" / ".join(f"{learned.median(a, b_only=True):.1f}" for a in AXES))
        else:
            err = ["n/a", "n/a", "n/a"]
        lim = f"{1000 * task.success.max_translation:g} / {math.degrees(task.success.max_rotation):g}"
        lines.append(f"| {name} | {cells[0]} | {cells[1]} | {' | '.join(err)} | {lim} |")
    shapes = {len(le.t_mm) for _, le in per_task.values() if le.available}
    if shapes:
        lines += ["", f"Learned errors from {', '.join(str(s) for s in sorted(shapes))} test shapes per task. B's estimate "
                  "alone can exceed the combined error: the two-step network predicts A from its own estimate of B, so the "
                  "two errors partly cancel. The swept error has a random direction; the learned translation error is not "
                  "isotropic (medians along A's insertion axis / across it):", ""]
        lines += [f"- {name}: {float(np.median(le.axial_mm)):.1f} mm along / {float(np.median(le.lateral_mm)):.1f} mm across"
                  for name, (_, le) in per_task.items() if le.available]
    notes = [f"- {name}: {learned.note}" for name, (_, learned) in per_task.items() if not learned.available]
    if notes:
        lines += ["", *notes]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------- the sweep
@dataclass
class TaskState:
    """One task's sweep in progress: the task as read, its store (``<out>/<task>.json``) and the learned errors."""

    spec: TaskSpec
    store: TrialStore
    learned: LearnedErrors = field(default_factory=lambda: LearnedErrors(LEARNED_POLICY, note="not measured"))

    @property
    def records(self) -> list[TrialRecord]:
        return [TrialRecord.from_json(r, str(self.store.path)) for r in self.store.records]


def prepare(cfg: SweepConfig, fresh: bool = False, lock: bool = True) -> dict[str, TaskState]:
    """Each task read (a bad task file is a ConfigError here, before any trial) with the trials its store in
    ``cfg.out`` already holds (none with ``fresh``: they are discarded at the first new trial); a store of another
    sweep is refused. ``lock``: each store is locked until :func:`close`."""
    states: dict[str, TaskState] = {}
    try:
        for name in cfg.tasks:
            task = get_task(name)
            policy = make_policy(POLICY, task=name)
            try:
                model = policy.fingerprint
            finally:
                policy.close()
            identity = run_identity(base_spec(cfg, task), task, model)
            store = open_sweep_store(cfg.out / f"{name}.json", identity, STORE_AXES, _decode, fresh, migrate_v1(identity), lock)
            states[name] = TaskState(task, store)
    except BaseException:
        close(states)
        raise
    return states


def close(states: Mapping[str, object]) -> None:
    """Let go of every store's lock (either sweep's states)."""
    for s in states.values():
        s.store.close()  # type: ignore[attr-defined]


def batches(cfg: SweepConfig, states: Mapping[str, TaskState]) -> list[Batch]:
    cells = sweep_cells(cfg)
    return [Batch(s.spec, base_spec(cfg, s.spec), s.store, cells, encode=_encode, label=name) for name, s in states.items()]


def missing_trials(cfg: SweepConfig, states: Mapping[str, TaskState]) -> int:
    return sum(1 for b in batches(cfg, states) for _ in b.pending())


def run_sweep(cfg: SweepConfig, states: dict[str, TaskState], pool: TrialPool | None = None, progress: str | None = None) -> int:
    """Run every missing trial of every task through the batch runner on ``pool`` (else one of ``cfg.backend``,
    ``cfg.workers``); returns how many ran. Each finished trial rewrites its task's store, each finished level its
    CSV and plot, and ``summary.md`` follows; an interrupt loses at most the trials in flight."""
    todo = batches(cfg, states)

    def level_done(b: Batch, cell: Cell, r: TrialResult) -> None:
        if is_complete(Condition(**cell.record), states[b.label].records, cfg.seeds):
            write_task_outputs(cfg, states, b.label)

    ran = 0
    if any(True for b in todo for _ in b.pending()):
        with closing(open_pool(cfg.backend, cfg.workers, cfg.address)) if pool is None else nullcontext(pool) as p:
            ran = run_batches(todo, p, on_result=level_done, progress=progress)
    for name in states:
        write_task_outputs(cfg, states, name)
    return ran


def write_task_outputs(cfg: SweepConfig, states: dict[str, TaskState], name: str) -> None:
    """``<task>.csv`` and ``<task>.png`` from the finished levels, then ``summary.md`` over every task."""
    state = states[name]
    rows = task_rows(cfg, name, state.records)
    write_csv(cfg.out / f"{name}.csv", rows)
    plot_task(cfg.out / f"{name}.png", state.spec, cfg, rows, state.learned)
    per_task = {n: (task_rows(cfg, n, s.records), s.learned) for n, s in states.items()}
    replace_atomically(cfg.out / "summary.md", lambda f: f.write(summary_markdown(cfg, per_task)))
