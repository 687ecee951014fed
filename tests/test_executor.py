"""The executor's failure monitors and step running, on plans built by hand in a real bread scene.

Each plan is a few seconds of simulated time: a joint move above A's grasp, a straight approach,
a close, a short lift and whatever the test needs after that. Poses are the simulator's truth
(the tests judge the executor, not a policy or the planner's candidate search).
"""

from __future__ import annotations

import numpy as np
import pytest

from simassembly.control.executor import Executor
from simassembly.control.ik import IKSolver
from simassembly.control.insertion import GuardedInsertion
from simassembly.control.planner import PlannerConfig, plan_assembly
from simassembly.control.trajectory import Phase, Segment, Unstable
from simassembly.eval.trial import setup_trial
from simassembly.sim import robot
from simassembly.tasks import get_task

LIFT = 0.06  # [m] the synthetic plans lift A this far


def _bread():
    return setup_trial(get_task("bread"), 0)


def _hold(phase: Phase, q: np.ndarray, duration: float, g0: float, g1: float | None = None) -> Segment:
    return Segment(phase, np.array([q, q]), duration, g0, g0 if g1 is None else g1)


@pytest.fixture(scope="module")
def grasp():
    """Joint waypoints [rad] of a top-down grasp of A at its true pose and a straight lift, and the gripper ctrls."""
    setup = _bread()
    scene = setup.scene
    grasp = setup.pair.grasps[0]
    T_world_tcp_grasp = scene.pose_a() @ grasp.T_a_tcp
    assert T_world_tcp_grasp[2, 2] < -0.99  # the approach points down
    T_pre, T_lift = T_world_tcp_grasp.copy(), T_world_tcp_grasp.copy()
    T_pre[2, 3] += 0.08
    T_lift[2, 3] += LIFT
    ik = IKSolver(setup.task)
    q_home = scene.data.qpos[scene.robot_ids.arm_qpos_adr].copy()
    q_pre = ik.solve(T_pre, q_home)
    assert q_pre is not None
    approach = ik.solve_line(T_pre, T_world_tcp_grasp, q_pre)
    lift = ik.solve_line(T_world_tcp_grasp, T_lift, approach[-1])
    assert approach is not None and lift is not None
    return {"q_home": q_home, "q_pre": q_pre, "approach": approach, "lift": lift,
            "open": robot.ctrl_for_opening(grasp.width + 0.025), "closed": robot.GRIPPER_CLOSED}


def _pick(g: dict, closed: float | None = None) -> list[Segment]:
    """Above A, down, close, lift: 3.8 s."""
    c = g["closed"] if closed is None else closed
    return [
        Segment(Phase.TO_PRE_GRASP, np.array([g["q_home"], g["q_pre"]]), 1.0, robot.GRIPPER_OPEN, g["open"]),
        Segment(Phase.APPROACH, g["approach"], 1.0, g["open"], g["open"]),
        _hold(Phase.CLOSE, g["approach"][-1], 0.8, c),
        Segment(Phase.LIFT, g["lift"], 1.0, c, c),
    ]


def test_a_correct_grasp_passes_every_monitor_and_every_step_runs(grasp):
    """A whole pick-and-place by hand (5 s): no monitor fires, every phase of every step is recorded, in order."""
    setup = _bread()
    z_a0 = setup.scene.pose_a()[2, 3]  # [m]
    q_up, c = grasp["lift"][-1], grasp["closed"]
    down = grasp["lift"][::-1]  # back down the lift line
    plan = _pick(grasp) + [
        _hold(Phase.TRANSIT, q_up, 0.3, c),
        Segment(Phase.DESCEND, down[: len(down) // 2 + 1], 0.4, c, c),
        Segment(Phase.INSERT, down[len(down) // 2:], 0.4, c, c),
        _hold(Phase.RELEASE, down[-1], 0.6, c, grasp["open"]),
        Segment(Phase.RETREAT, grasp["approach"][::-1], 0.5, grasp["open"], grasp["open"]),
    ]
    ticks = []
    ex = Executor(setup.scene, on_tick=lambda s: ticks.append(s.data.time))
    res = ex.execute(plan)
    assert res.failure is None, res.detail
    assert res.phases_done == list(Phase)
    n_ticks = sum(int(np.ceil(s.duration / ex.control_dt)) for s in plan)
    assert len(ticks) == n_ticks and res.sim_time == pytest.approx(n_ticks * ex.control_dt)
    assert abs(setup.scene.pose_a()[2, 3] - z_a0) < 0.01  # A set back down


class _CountingStep:
    """A test double of a multi-phase step: ``ticks`` control ticks per phase at ``q``, and a record of what ran."""

    def __init__(self, phases: tuple[Phase, ...], q: np.ndarray, gripper: float = robot.GRIPPER_OPEN, ticks: int = 1):
        self.phases, self.q, self.gripper, self.ticks, self.ran = phases, q, gripper, ticks, []

    @property
    def duration(self) -> float:
        return 0.0

    def run(self, arm, notes):
        for p in self.phases:
            for _ in range(self.ticks):
                bad = arm.step(self.q, self.gripper)
                if bad:
                    raise Unstable(bad, p)
            self.ran.append(p)
            yield p
        notes.append(f"ran {len(self.ran)}")


def test_the_executor_runs_every_step_it_is_given_and_stops_a_step_when_a_monitor_fires():
    setup = _bread()
    q = setup.scene.data.qpos[setup.scene.robot_ids.arm_qpos_adr].copy()
    first = _CountingStep((Phase.TO_PRE_GRASP, Phase.APPROACH), q)
    # the gripper stays open through CLOSE (the gap is wide: no missed grasp); RELEASE/RETREAT have no monitor
    second = _CountingStep((Phase.CLOSE, Phase.RELEASE, Phase.RETREAT), q)
    res = Executor(setup.scene).execute([first, _hold(Phase.TRANSIT, q, 0.05, robot.GRIPPER_OPEN), second])
    assert res.failure is None, res.detail
    assert res.phases_done == [Phase.TO_PRE_GRASP, Phase.APPROACH, Phase.TRANSIT, Phase.CLOSE, Phase.RELEASE, Phase.RETREAT]
    assert first.ran == list(first.phases) and second.ran == list(second.phases)
    assert res.notes == ["ran 2", "ran 3"]  # a step's notes reach the result

    # the gripper closed on nothing (1 s from fully open): the monitor stops the step after CLOSE, and no later step runs
    setup = _bread()
    closing = _CountingStep((Phase.CLOSE, Phase.LIFT), q, gripper=robot.GRIPPER_CLOSED, ticks=100)
    later = _CountingStep((Phase.TRANSIT,), q)
    res = Executor(setup.scene).execute([closing, later])
    assert res.failure == "missed_grasp" and res.phases_done == [], res.detail
    assert closing.ran == [Phase.CLOSE] and later.ran == []


def test_closing_far_from_a_is_a_missed_grasp(grasp):
    """The pads close 8 cm above A (at the pre-grasp): nothing between them."""
    setup = _bread()
    plan = [Segment(Phase.TO_PRE_GRASP, np.array([grasp["q_home"], grasp["q_pre"]]), 1.0, robot.GRIPPER_OPEN, grasp["open"]),
            _hold(Phase.CLOSE, grasp["q_pre"], 0.8, grasp["closed"]),
            Segment(Phase.LIFT, grasp["lift"], 1.0, grasp["closed"], grasp["closed"])]
    res = Executor(setup.scene).execute(plan)
    assert res.failure == "missed_grasp" and "pads closed" in res.detail, res.detail
    assert res.phases_done == [Phase.TO_PRE_GRASP]


def test_lifting_with_the_gripper_open_is_a_missed_grasp(grasp):
    """CLOSE passes (the open pads are far apart), but A stays on the table while the TCP rises."""
    setup = _bread()
    res = Executor(setup.scene).execute(_pick(grasp, closed=grasp["open"]))
    assert res.failure == "missed_grasp" and "A rose" in res.detail, res.detail
    assert res.phases_done == [Phase.TO_PRE_GRASP, Phase.APPROACH, Phase.CLOSE]


def test_a_teleported_out_of_the_hand_during_transit_is_dropped(grasp):
    setup = _bread()
    scene = setup.scene
    q_up, c = grasp["lift"][-1], grasp["closed"]
    plan_pick = _pick(grasp)
    t_transit = sum(s.duration for s in plan_pick)  # [s] executor time when TRANSIT begins
    ex = None

    def shove(s):
        if ex.sim_time > t_transit + 0.1 and not shove.done:  # once, mid-transit: A 15 cm aside, at rest
            s.data.qpos[s.a_qpos_adr + 1] -= 0.15
            s.data.qvel[s.a_dof_adr: s.a_dof_adr + 6] = 0.0
            shove.done = True

    shove.done = False
    ex = Executor(scene, on_tick=shove)
    res = ex.execute(plan_pick + [_hold(Phase.TRANSIT, q_up, 0.3, c), _hold(Phase.DESCEND, q_up, 0.3, c)])
    assert shove.done
    assert res.failure == "dropped" and "during transit" in res.detail, res.detail
    assert res.phases_done == [Phase.TO_PRE_GRASP, Phase.APPROACH, Phase.CLOSE, Phase.LIFT]


def test_opening_the_gripper_mid_transit_drops_a(grasp):
    setup = _bread()
    q_up, c = grasp["lift"][-1], grasp["closed"]
    res = Executor(setup.scene).execute(_pick(grasp) + [_hold(Phase.TRANSIT, q_up, 1.0, c, robot.GRIPPER_OPEN)])
    assert res.failure == "dropped" and "during transit" in res.detail, res.detail


def test_nan_in_the_state_is_unstable(grasp):
    setup = _bread()
    ticks = []

    def poison(s):
        ticks.append(1)
        if len(ticks) == 30:
            s.data.qvel[0] = np.nan

    res = Executor(setup.scene, on_tick=poison).execute(_pick(grasp))
    assert res.failure == "unstable" and res.detail == "NaN or Inf in the state during to_pre_grasp", res.detail
    assert res.phases_done == [] and len(ticks) == 30


class _NoIK:
    def solve_line(self, T_start, T_end, q_start):
        return None


class _ArmAt:
    """An Arm that stays where it is: TCP at ``T`` (4x4 [m]), records each command."""

    control_dt = 0.01

    def __init__(self, T: np.ndarray):
        self.T, self.commands = T, []

    def step(self, q_arm, gripper, qd_arm=None):
        self.commands.append((np.array(q_arm), gripper))

    def tcp_pose(self):
        return self.T.copy()

    def joint_positions(self):
        return np.zeros(6)


def test_a_search_retreat_without_an_ik_line_holds_in_place_with_the_planned_timing_and_gripper():
    q_rest = np.linspace(0.1, 0.6, 6)
    retreat = Segment(Phase.RETREAT, np.zeros((3, 6)), 0.25, 40.0, 40.0)
    step = GuardedInsertion(insert=retreat, release=retreat, retreat=retreat, T_world_tcp_start=np.eye(4),
                            T_world_tcp_seat=np.eye(4), axis=np.array([1.0, 0.0, 0.0]), radius=0.009, pitch=0.0008,
                            ik=_NoIK(), retreat_distance=0.1)
    arm = _ArmAt(np.eye(4))
    seg = step._retreat_from(arm, q_rest)
    assert seg.phase is Phase.RETREAT and seg.duration == retreat.duration
    assert list(seg.run(arm, [])) == [Phase.RETREAT]
    assert len(arm.commands) == 25 and all(np.allclose(q, q_rest) and g == 40.0 for q, g in arm.commands)


@pytest.mark.slow
def test_a_search_insertion_plan_runs_every_phase_and_retreats_by_the_planned_distance():
    """The plug's planned steps end in a guarded insertion that owns insert, release and retreat."""
    setup = setup_trial(get_task("plug"), 0)
    scene = setup.scene
    q0 = scene.data.qpos[scene.robot_ids.arm_qpos_adr].copy()
    cfg = PlannerConfig(retreat_distance=0.06)
    plan = plan_assembly(setup.task, setup.pair, scene.pose_a(), scene.pose_b(), q0, cfg)
    assert [p for step in plan.steps for p in step.phases] == list(Phase)
    search = plan.steps[-1]
    assert isinstance(search, GuardedInsertion) and search.retreat_distance == cfg.retreat_distance
    tcp = []  # [m] the TCP after every tick
    ex = Executor(scene, on_tick=lambda s: tcp.append(s.data.site_xpos[s.robot_ids.tcp_site].copy()))
    res = ex.execute(plan.steps)
    assert res.failure is None, res.detail
    assert res.phases_done == list(Phase)
    assert len(res.notes) == 1 and res.insertion is res.notes[0] and str(res.notes[0]).startswith("insertion: ")
    assert res.insertion.went_in and res.insertion.steps[0].strategy == "straight"
    # the retreat (its planned duration) backed the TCP out along its approach axis by the planned distance
    n = int(np.ceil(search.retreat.duration / ex.control_dt))
    back = tcp[-n - 1] - tcp[-1]
    approach = ex.tcp_pose()[:3, 2]
    assert float(back @ approach) == pytest.approx(cfg.retreat_distance, abs=0.005)
    assert np.linalg.norm(back - (back @ approach) * approach) < 0.005
