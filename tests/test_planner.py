"""The grasp-and-place planner through its public outputs: candidates, symmetry, top-down pick, reach, equivariance."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from simassembly.control.planner import PlannerConfig, grasp_candidates, leading_point_in_tcp, plan_assembly
from simassembly.errors import PlanningError
from simassembly.eval.trial import setup_trial
from simassembly.geometry import invert_pose, make_pose, rot_x, rot_z
from simassembly.tasks import get_task
from simassembly.tasks.refinement import RefinementInput, refine_estimate

# cup: A (lid) symmetric about its axis, four grasps; bread: a 180-degree symmetry, one grasp;
# plug: B on the wall, A inserted sideways
TASKS = ["cup", "bread", "plug"]
FLIP = make_pose(rot_z(math.pi))  # the parallel jaw's 180-degree turn about the approach axis
DOWN = np.array([0.0, 0.0, -1.0])
# the planner plans with the estimates as given (the refine stage, tests/test_placement_prior.py, comes before it)
RAW = PlannerConfig()


@functools.cache
def _setup(task: str):
    setup = setup_trial(get_task(task), 0)
    q_start = setup.scene.data.qpos[setup.scene.robot_ids.arm_qpos_adr].copy()
    return setup, setup.scene.pose_a(), setup.scene.pose_b(), q_start


@functools.cache
def _plan(task: str):
    setup, Ta, Tb, q = _setup(task)
    return plan_assembly(setup.task, setup.pair, Ta, Tb, q, RAW)


def _is_rigid(T: np.ndarray) -> bool:
    R = T[:3, :3]
    return (T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1]) and np.allclose(R.T @ R, np.eye(3), atol=1e-9)
            and abs(np.linalg.det(R) - 1.0) < 1e-9)


def _symmetry_of(pair, T_a_tcp: np.ndarray, width: float) -> float:
    """Smallest symmetry-group distance [rad] over A's grasps (and their jaw flips) that T_a_tcp is a copy of.

    T_a_tcp = S @ g (@ flip) with S a rotation of A's symmetry group: S = R_tcp @ R_g^T must be a symmetry,
    and the TCP position must be g's position turned by S.
    """
    best = math.inf
    for g in pair.grasps:
        if abs(g.width - width) > 1e-12:
            continue
        for f in (np.eye(4), FLIP):
            base = g.T_a_tcp @ f
            S = T_a_tcp[:3, :3] @ base[:3, :3].T
            if np.allclose(S @ base[:3, 3], T_a_tcp[:3, 3], atol=1e-9):
                best = min(best, pair.symmetry_a.rotation_error(S, np.eye(3)))
    return best


# ----------------------------------------------------------------------------- candidates


@pytest.mark.parametrize("task", ["cup", "bread", "plug", "flower"])
@pytest.mark.parametrize("n_samples", [4, 16])
def test_candidates_are_grasps_times_symmetry_times_jaw_flip(task, n_samples):
    pair = _setup(task)[0].pair
    sym = pair.symmetry_a
    cands = grasp_candidates(pair, n_samples)
    n_sym = len(sym.elements(n_samples))
    # a continuous symmetry is sampled n_samples times (times any discrete part); a discrete one ignores n_samples
    assert n_sym == (n_samples if sym.continuous_axis is not None else 1) * len(sym.discrete)
    assert len(cands) == len(pair.grasps) * n_sym * 2
    poses = np.array([T for T, _ in cands])
    for T, width in cands:
        assert _is_rigid(T)
        assert _symmetry_of(pair, T, width) < 1e-9
        # the jaw's flip of every candidate is a candidate too
        assert np.min(np.abs(poses - T @ FLIP).reshape(len(poses), -1).max(axis=1)) < 1e-12


def test_continuous_symmetry_sampling_follows_n_samples():
    pair = _setup("cup")[0].pair
    assert pair.symmetry_a.continuous_axis is not None
    counts = {n: len(grasp_candidates(pair, n)) for n in (3, 8, 16)}
    assert counts == {n: 2 * len(pair.grasps) * len(pair.symmetry_a.discrete) * n for n in counts}


# ----------------------------------------------------------------------------- the chosen plan


@pytest.mark.parametrize("task", TASKS)
def test_grasp_pose_is_the_a_estimate_times_the_chosen_grasp(task):
    setup, Ta, _, _ = _setup(task)
    plan = _plan(task)
    assert _is_rigid(plan.T_a_tcp) and _is_rigid(plan.T_world_tcp_grasp) and _is_rigid(plan.T_world_tcp_place)
    np.testing.assert_allclose(plan.T_world_tcp_grasp, Ta @ plan.T_a_tcp, atol=1e-12)
    # the chosen grasp is one of A's grasps moved by a symmetry of A, with that grasp's width
    assert _symmetry_of(setup.pair, plan.T_a_tcp, plan.grasp_width) < 1e-6
    assert 1 <= plan.candidates_tried <= PlannerConfig().max_candidates


@pytest.mark.parametrize("task", TASKS)
def test_place_differs_from_the_grasp_by_a_symmetry_of_a(task):
    setup, _, Tb, _ = _setup(task)
    plan = _plan(task)
    T_b_place = invert_pose(Tb) @ plan.T_world_tcp_place
    elements = setup.pair.symmetry_a.elements(PlannerConfig().symmetry_samples)
    err = min(np.abs(T_b_place - make_pose(S) @ plan.T_a_tcp).max() for S in elements)
    assert err < 1e-9


@pytest.mark.parametrize("task", TASKS)
def test_pick_approach_points_within_60_deg_of_down(task):
    cfg = PlannerConfig()
    assert cfg.min_down_cos == pytest.approx(math.cos(math.radians(60)))
    assert _plan(task).T_world_tcp_grasp[:3, 2] @ DOWN >= cfg.min_down_cos


@pytest.mark.parametrize("task", ["bread", "plug"])
def test_tilted_a_estimate_keeps_the_pick_from_above(task):
    """A tilted 40 deg: the pick tilts with it but stays within the configured cone; a narrower cone refuses it."""
    setup, Ta, Tb, q = _setup(task)
    tilted = Ta.copy()
    tilted[:3, :3] = rot_x(math.radians(40)) @ Ta[:3, :3]
    plan = plan_assembly(setup.task, setup.pair, tilted, Tb, q, RAW)
    down = plan.T_world_tcp_grasp[:3, 2] @ DOWN
    assert PlannerConfig().min_down_cos <= down < math.cos(math.radians(30))
    with pytest.raises(PlanningError) as e:
        plan_assembly(setup.task, setup.pair, tilted, Tb, q, PlannerConfig(min_down_cos=math.cos(math.radians(30))))
    assert e.value.reason == "unreachable"


@pytest.mark.parametrize("task", TASKS)
def test_the_placement_prior_takes_a_tilt_out_of_the_pick(task):
    """The same 40 deg tilt through the refine stage (the prior on by default): A is known to lie on a rest pose,
    so the pick is the one the untilted estimate gets."""
    setup, Ta, Tb, q = _setup(task)
    tilted = Ta.copy()
    tilted[:3, :3] = rot_x(math.radians(40)) @ Ta[:3, :3]
    c = setup.scene.center_a_local
    tilted[:3, 3] = Ta[:3, :3] @ c + Ta[:3, 3] - tilted[:3, :3] @ c  # turned about A's centre
    held = refine_estimate(setup.task, setup.pair, RefinementInput(tilted, Tb))
    plan = plan_assembly(setup.task, setup.pair, held.T_world_a, held.T_world_b, q)
    assert plan.T_world_tcp_grasp[:3, 2] @ DOWN > math.cos(math.radians(12))


@pytest.mark.parametrize("task", TASKS)
def test_a_tilted_80_deg_has_no_grasp_from_above(task):
    setup, Ta, Tb, q = _setup(task)
    tilted = Ta.copy()
    tilted[:3, :3] = rot_x(math.radians(80)) @ Ta[:3, :3]
    with pytest.raises(PlanningError) as e:
        plan_assembly(setup.task, setup.pair, tilted, Tb, q, RAW)
    assert e.value.reason == "unreachable"


# ----------------------------------------------------------------------------- reach


@pytest.mark.parametrize("task, moved", [("cup", "a"), ("bread", "b"), ("plug", "b")])
def test_poses_3_m_away_are_unreachable(task, moved):
    setup, Ta, Tb, q = _setup(task)
    far = make_pose(translation=[3.0, 0.0, 0.0])
    Ta, Tb = (far @ Ta, Tb) if moved == "a" else (Ta, far @ Tb)
    with pytest.raises(PlanningError) as e:  # every candidate is out of reach: the first four are enough to try
        plan_assembly(setup.task, setup.pair, Ta, Tb, q, PlannerConfig(max_candidates=4))
    assert e.value.reason == "unreachable"


# ----------------------------------------------------------------------------- equivariance


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("delta", [[0.03, -0.02, 0.0], [-0.04, 0.03, 0.01]])
def test_grasp_moves_with_a_shifted_a_estimate(task, delta):
    setup, Ta, Tb, q = _setup(task)
    plan = _plan(task)
    shift = make_pose(translation=delta)
    moved = plan_assembly(setup.task, setup.pair, shift @ Ta, Tb, q, RAW)
    np.testing.assert_allclose(moved.T_a_tcp, plan.T_a_tcp, atol=1e-9)
    np.testing.assert_allclose(moved.T_world_tcp_grasp, shift @ plan.T_world_tcp_grasp, atol=1e-9)
    np.testing.assert_allclose(moved.T_world_tcp_place, plan.T_world_tcp_place, atol=1e-9)
    assert moved.grasp_width == plan.grasp_width


@pytest.mark.parametrize("task", TASKS)
def test_place_moves_with_a_shifted_b_estimate(task):
    """B shifted within its mount (along the table, or along the wall for plug): the place follows, the grasp does not."""
    setup, Ta, Tb, q = _setup(task)
    plan = _plan(task)
    shift = make_pose(translation=[0.0, 0.03, 0.02] if setup.task.mount == "wall" else [0.03, -0.02, 0.0])
    moved = plan_assembly(setup.task, setup.pair, Ta, shift @ Tb, q, RAW)
    np.testing.assert_allclose(moved.T_a_tcp, plan.T_a_tcp, atol=1e-9)
    np.testing.assert_allclose(moved.T_world_tcp_grasp, plan.T_world_tcp_grasp, atol=1e-9)
    np.testing.assert_allclose(moved.T_world_tcp_place, shift @ plan.T_world_tcp_place, atol=1e-9)


def test_the_leading_point_is_the_plugs_pin_tips_in_the_tcp_frame():
    """The point a jammed insertion turns A about: the centroid of the pins' tip faces (A's vertices farthest
    along the insertion axis), given in the TCP frame of the chosen grasp."""
    task = get_task("plug")
    for shape in task.test_seeds[:3]:
        pair = task.make_pair(shape)
        f = pair.features
        g = pair.grasps[0].T_a_tcp
        T_place = make_pose(rot_z(0.3)) @ g  # any placement: the point is A's, carried by the grasp
        ins = T_place[:3, :3] @ invert_pose(g)[:3, :3] @ pair.insertion_axis
        p_tcp = leading_point_in_tcp(pair.a.mesh.vertices, g, T_place, ins)
        p_a = g[:3, :3] @ p_tcp + g[:3, 3]  # back into A's frame
        assert abs(p_a[1] - (f.socket_face_y - f.pin_length)) < 1e-3  # at the tips (within the 1 mm band)
        assert abs(p_a[0]) < 1e-6 and abs(p_a[2]) < 1e-3  # between the two pins, at their height
