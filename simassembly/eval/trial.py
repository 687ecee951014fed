"""One trial, stage by stage: build -> scan + predict -> refine -> plan -> execute -> settle -> check.

* :func:`setup_trial` builds the scene at the seeded initial pose;
* :func:`predict` scans it and asks the policy (an :class:`Estimate`: the prediction and the clouds it saw);
* :func:`refine` holds the estimate to what the category and the cell promise (``tasks/refinement.py``:
  the outline, then the placement prior), whatever the policy;
* :func:`execute_prediction` runs the rest: plan (``control/planner.py``), execute, settle, check.

Seeding (``simassembly/seeding.py``): trial ``seed`` picks the test shape
``test_seeds[seed % n_test]``, its initial pose and its scan; the policy is
reseeded with the same ``seed``. Same seed -> same trial.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from ..control.executor import Executor, ExecutorConfig
from ..control.planner import PlannerConfig, plan_assembly
from ..errors import PlanningError, PolicyError
from ..families.base import ObjectPair
from ..geometry import relative_pose_error
from ..policies.base import GroundTruth, Policy, PosePrediction
from ..policies.boundary import call_policy, checked_prediction
from ..seeding import scan_rng, shape_seed_for_trial, trial_rng
from ..sim.scene import Scene, build_scene
from ..sim.sensor import DEFAULT_SENSOR, SensorModel, get_sensor
from ..tasks import TaskSpec
from ..tasks.refinement import RefinedEstimate, RefinementConfig, RefinementInput, refine_estimate
from .checks import CheckConfig, check_trial
from .stages import Stage, trial_stage

SPLITS = ("test", "train")


@dataclass
class TrialResult:
    """Outcome of one trial; errors in [mm] and [deg], times in [s]."""

    task: str
    policy: str
    seed: int
    shape_seed: int
    success: bool
    failure: str | None
    detail: str
    t_err_mm: float  # final A-relative-to-B error vs assembled
    r_err_deg: float
    pred_err_a_mm: float = float("nan")  # the policy's pose errors (symmetry-aware)
    pred_err_a_deg: float = float("nan")
    pred_err_b_mm: float = float("nan")
    pred_err_b_deg: float = float("nan")
    outline_turn_deg: float = float("nan")  # the outline refinement's turn of A's estimate (NaN: not applied)
    sim_time: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)
    final_pose_a: list[list[float]] | None = None
    final_pose_b: list[list[float]] | None = None
    stage: str = Stage.NONE.value  # furthest stage reached (eval.stages.STAGES); "assembled" iff success
    insertion: dict | None = None  # what a guarded insertion did (InsertionOutcome.to_json); None: none ran

    def to_json(self) -> dict:
        return asdict(self)


def failed_result(task: TaskSpec, policy: Policy | str, seed: int, split: str, failure: str, detail: str,
                  timings: dict[str, float] | None = None) -> TrialResult:
    """A trial that ended before there was an outcome to measure (an internal error, a policy that failed)."""
    nan = float("nan")
    name = policy if isinstance(policy, str) else policy.name
    return TrialResult(task=task.name, policy=name, seed=seed, shape_seed=trial_shape_seed(task, seed, split),
                       success=False, failure=failure, detail=detail, t_err_mm=nan, r_err_deg=nan, timings=dict(timings or {}))


def trial_shape_seed(task: TaskSpec, seed: int, split: str = "test") -> int:
    """The shape seed a trial of ``seed`` uses on ``split`` (``seeding.shape_seed_for_trial``)."""
    return shape_seed_for_trial(task.test_seeds if split == "test" else task.train_seeds, seed)


def _pose_error(T_est: np.ndarray, T_true: np.ndarray, symmetry, center: np.ndarray) -> tuple[float, float]:
    """Error of an estimated object pose [mm, deg]: its centre's displacement, its rotation modulo symmetry."""
    t, r = relative_pose_error(T_est, T_true, symmetry, center)
    return t * 1000.0, math.degrees(r)


@dataclass
class TrialSetup:
    """A built trial before any prediction: the scene at its seeded initial pose."""

    task: TaskSpec
    seed: int
    shape_seed: int
    pair: ObjectPair
    scene: Scene
    timings: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Estimate:
    """The predict stage's output: the policy's poses and the clouds it was given ((N, 3) world [m]; empty for
    an oracle, which is handed the truth instead)."""

    prediction: PosePrediction
    cloud_a: np.ndarray
    cloud_b: np.ndarray


def setup_trial(task: TaskSpec, seed: int, split: str = "test") -> TrialSetup:
    t0 = time.perf_counter()
    shape_seed = trial_shape_seed(task, seed, split)
    pair = task.make_pair(shape_seed)
    scene = build_scene(task, pair, trial_rng(seed))
    return TrialSetup(task, seed, shape_seed, pair, scene, {"build": time.perf_counter() - t0})


def ground_truth(scene: Scene) -> GroundTruth:
    Ta, Tb = scene.pose_a(), scene.pose_b()
    return GroundTruth(Ta, Tb, Ta[:3, :3] @ scene.center_a_local + Ta[:3, 3], Tb[:3, :3] @ scene.center_b_local + Tb[:3, 3])


def predict(setup: TrialSetup, policy: Policy, sensor: SensorModel | None = None) -> Estimate:
    """Scan + predict: only the oracles are handed the truth; every other policy gets the camera clouds alone,
    as ``sensor`` reports them (``sim/sensor.py``; None: the shared default, ``DEFAULT_SENSOR``).

    Records ``timings["scan"]`` and ``timings["predict"]`` (the policy's latency, [s]; for a served policy
    also ``timings["policy_server"]``, its compute time on the server). Raises :class:`PolicyError` when the
    policy fails or returns something that is not a :class:`PosePrediction` of rigid transforms.
    """
    t1 = time.perf_counter()
    call_policy("reseed", lambda: policy.reseed(setup.seed))
    # read once per trial; an outside policy is a GuardedPolicy, whose answer is False whatever the policy claims
    if call_policy("uses_ground_truth", lambda: policy.uses_ground_truth) is True:
        policy.observe_ground_truth(ground_truth(setup.scene))
        cloud_a = cloud_b = np.zeros((0, 3))
    else:
        from ..sim.perception import CameraConfig, scan_clouds

        sensor = get_sensor(DEFAULT_SENSOR) if sensor is None else sensor
        cloud_a, cloud_b = scan_clouds(setup.scene, CameraConfig(sensor=sensor), rng=scan_rng(setup.seed))
    t2 = time.perf_counter()
    setup.timings["scan"] = t2 - t1
    returned = call_policy("predict", lambda: policy.predict(cloud_a, cloud_b))
    setup.timings["predict"] = time.perf_counter() - t2
    server = getattr(policy, "last_server_s", None)
    if isinstance(server, float):
        setup.timings["policy_server"] = server
    return Estimate(checked_prediction(returned), cloud_a, cloud_b)  # copies, validated: later writes do not reach the plan


def refine(setup: TrialSetup, estimate: Estimate, config: RefinementConfig | None = None) -> RefinedEstimate:
    """The refine stage (``tasks/refinement.py``): the poses the planner plans with; records ``timings["refine"]``."""
    t0 = time.perf_counter()
    pred = estimate.prediction
    refined = refine_estimate(setup.task, setup.pair, RefinementInput(pred.T_world_a, pred.T_world_b, estimate.cloud_a), config)
    setup.timings["refine"] = time.perf_counter() - t0
    return refined


def execute_prediction(setup: TrialSetup, policy_name: str, estimate: Estimate,
                       planner_config: PlannerConfig | None = None, executor_config: ExecutorConfig | None = None,
                       check_config: CheckConfig | None = None, on_tick: Callable[[Scene], None] | None = None,
                       refinement_config: RefinementConfig | None = None) -> TrialResult:
    """Refine the estimate, plan with it, execute in physics, settle and check. The result's ``pred_err_*`` are
    the policy's own errors, before the refinement."""
    task, pair, scene, timings = setup.task, setup.pair, setup.scene, setup.timings
    pred = estimate.prediction
    truth = ground_truth(scene)
    ea = _pose_error(pred.T_world_a, truth.T_world_a, pair.symmetry_a, scene.center_a_local)
    eb = _pose_error(pred.T_world_b, truth.T_world_b, pair.symmetry_b, scene.center_b_local)
    pred_errs = dict(pred_err_a_mm=ea[0], pred_err_a_deg=ea[1], pred_err_b_mm=eb[0], pred_err_b_deg=eb[1])

    def result(success: bool, failure: str | None, detail: str, **kw) -> TrialResult:
        t_mm, r_deg = _pose_error(scene.pose_a(), scene.pose_b(), pair.symmetry_a, scene.center_a_local)
        return TrialResult(task=task.name, policy=policy_name, seed=setup.seed, shape_seed=setup.shape_seed,
                           success=success, failure=failure, detail=detail, t_err_mm=t_mm, r_err_deg=r_deg,
                           timings=timings, final_pose_a=scene.pose_a().tolist(), final_pose_b=scene.pose_b().tolist(),
                           **pred_errs, **kw)

    refined = refine(setup, estimate, refinement_config)
    if refined.outline_turn is not None:
        pred_errs["outline_turn_deg"] = refined.outline_turn_deg
    t2 = time.perf_counter()
    q_start = scene.data.qpos[scene.robot_ids.arm_qpos_adr].copy()
    try:
        plan = plan_assembly(task, pair, refined.T_world_a, refined.T_world_b, q_start, planner_config)
    except PlanningError as exc:
        timings["plan"] = time.perf_counter() - t2
        return result(False, exc.reason, str(exc), stage=Stage.NONE.value)
    timings["plan"] = time.perf_counter() - t2

    t3 = time.perf_counter()
    ex = Executor(scene, executor_config, on_tick=on_tick)
    run = ex.execute(plan.steps)
    if run.failure is None:
        bad = ex.hold(task.success.settle_time)
        if bad:
            run.failure, run.detail = "unstable", f"{bad} while settling"
    timings["simulate"] = time.perf_counter() - t3
    insertion = None if run.insertion is None else run.insertion.to_json()
    if run.failure is not None:
        stage = trial_stage(run.phases_done, checked=False)
        detail = "; ".join(str(x) for x in (run.detail, *run.notes) if x)  # what the insertion did explains most drops
        return result(False, run.failure, detail, sim_time=ex.sim_time, stage=stage.value, insertion=insertion)

    t4 = time.perf_counter()
    chk = check_trial(scene, plan.grasp_width, check_config)
    timings["check"] = time.perf_counter() - t4
    detail = "; ".join(str(x) for x in (chk.detail, *run.notes) if x)
    stage = trial_stage(run.phases_done, checked=True, check_failure=chk.failure, success=chk.success)
    return result(chk.success, chk.failure, detail, sim_time=ex.sim_time, stage=stage.value, insertion=insertion)


def run_trial(task: TaskSpec, policy: Policy, seed: int, split: str = "test",
              planner_config: PlannerConfig | None = None, executor_config: ExecutorConfig | None = None,
              check_config: CheckConfig | None = None,
              on_tick: Callable[[Scene], None] | None = None, policy_name: str | None = None,
              sensor: SensorModel | None = None, refinement_config: RefinementConfig | None = None) -> TrialResult:
    """One whole trial: build, scan, predict, refine, plan, execute, settle, check. A policy that fails ends the
    trial as ``policy_error`` (an infrastructure failure: runs exclude it from success rates).
    ``policy_name`` labels the result (default ``policy.name``; a run passes its policy spec); ``sensor`` is
    the depth cameras' model (``sim/sensor.py``; None: the shared default, ``DEFAULT_SENSOR``, as every command)."""
    name = policy_name or policy.name
    setup = setup_trial(task, seed, split)
    try:
        estimate = predict(setup, policy, sensor)
    except PolicyError as exc:
        return failed_result(task, name, seed, split, "policy_error", str(exc), setup.timings)
    return execute_prediction(setup, name, estimate, planner_config, executor_config, check_config, on_tick, refinement_config)
