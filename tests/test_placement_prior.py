"""The placement prior: pose estimates held to the orientations and heights the cell gives a trial's objects."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from simassembly.geometry import axis_angle_to_matrix, make_pose, relative_pose_error, rotation_angle
from simassembly.tasks import get_task, task_names
from simassembly.tasks.initial_pose import hold_to_placement, nearest_turn, sample_initial_pose


def _turn_about_centre(T: np.ndarray, R_world: np.ndarray, centre_local: np.ndarray) -> np.ndarray:
    c = T[:3, :3] @ centre_local + T[:3, 3]
    R = R_world @ T[:3, :3]
    return make_pose(R, c - R @ centre_local)


def _centre(part) -> np.ndarray:
    return np.asarray(part.mesh.bounds.mean(0))


def _turns(axis: np.ndarray, angles: np.ndarray) -> Rotation:
    """Rotations by each of ``angles`` [rad] about the unit ``axis``, as one batch."""
    return Rotation.from_rotvec(angles[:, None] * axis[None, :])


def test_nearest_turn_matches_a_brute_force_search():
    rng = np.random.default_rng(0)
    for _ in range(20):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        bases = [axis_angle_to_matrix(v / np.linalg.norm(v), rng.uniform(0, math.pi)) for v in rng.normal(size=(3, 3))]
        R_est = axis_angle_to_matrix(axis, rng.uniform(-math.pi, math.pi)) @ bases[1]
        R_est = axis_angle_to_matrix(np.cross(axis, [0.3, 0.1, 0.9]) / np.linalg.norm(np.cross(axis, [0.3, 0.1, 0.9])), 0.2) @ R_est
        got = nearest_turn(R_est, bases, axis)
        coarse, fine = (_turns(axis, np.linspace(-math.pi, math.pi, n)) for n in (3601, 7201))
        best = min((Rotation.from_matrix(R_est).inv() * coarse * Rotation.from_matrix(M)).magnitude().min() for M in bases)
        assert rotation_angle(R_est.T @ got) <= best + 1e-6
        # the answer is one of the family: a turn about the axis of one base
        assert min((Rotation.from_matrix(got).inv() * fine * Rotation.from_matrix(M)).magnitude().min() for M in bases) < 1e-3


@pytest.mark.parametrize("task_name", task_names())
def test_true_start_poses_are_kept_and_a_tilt_is_removed(task_name):
    task = get_task(task_name)
    for seed in range(3):
        pair = task.make_pair(task.test_seeds[seed])
        start = sample_initial_pose(task, pair, np.random.default_rng(seed))
        Ta, Tb = hold_to_placement(task, pair, start.T_world_a, start.T_world_b)
        for T, T0, part in ((Ta, start.T_world_a, pair.a), (Tb, start.T_world_b, pair.b)):
            sym = pair.symmetry_a if part is pair.a else pair.symmetry_b
            t_err, r_err = relative_pose_error(T, T0, sym, _centre(part))
            assert t_err < 1e-9 and r_err < 1e-6  # the truth is a fixed point
        # a 12° tilt about a horizontal axis through each centre is taken out; a turn about the support's normal is not
        normal_b = np.array([1.0, 0.0, 0.0]) if task.mount == "wall" else np.array([0.0, 0.0, 1.0])
        tilt_axis_b = np.array([0.0, 0.6, 0.8]) if task.mount == "wall" else np.array([0.6, 0.8, 0.0])
        tilt, spin = math.radians(12), math.radians(7)
        Ta_est = _turn_about_centre(start.T_world_a, axis_angle_to_matrix(np.array([0.6, 0.8, 0.0]), tilt)
                                    @ axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), spin), _centre(pair.a))
        Tb_est = _turn_about_centre(start.T_world_b, axis_angle_to_matrix(tilt_axis_b, tilt)
                                    @ axis_angle_to_matrix(normal_b, spin), _centre(pair.b))
        Ta, Tb = hold_to_placement(task, pair, Ta_est, Tb_est)
        for T, T_est, T0, part, sym in ((Ta, Ta_est, start.T_world_a, pair.a, pair.symmetry_a),
                                        (Tb, Tb_est, start.T_world_b, pair.b, pair.symmetry_b)):
            c = _centre(part)
            assert np.allclose(T[:3, :3] @ c + T[:3, 3], T_est[:3, :3] @ c + T_est[:3, 3], atol=1e-12)  # centre kept
            r_before = relative_pose_error(T_est, T0, sym, c)[1]
            r_after = relative_pose_error(T, T0, sym, c)[1]
            if sym.continuous_axis is None:
                assert r_before > tilt  # (an axis of symmetry may absorb some of the tilt)
            # what stays is at most the 7° turn about the support's normal (less where a symmetry absorbs it)
            assert r_after < min(r_before + 1e-9, spin + math.radians(0.6)), (task_name, part.name, math.degrees(r_after))


@pytest.mark.parametrize("task_name", task_names())
def test_the_supports_heights_are_held_and_a_stands_is_not(task_name):
    """Estimates 9 mm off along every world axis: B's frame goes back onto the table top (the wall's plane), A's
    centre to its rest pose's height when A lies on the table; along the support, and A on a stand, stay off."""
    task = get_task(task_name)
    off = np.array([0.009, -0.009, 0.009])
    for seed in range(3):
        pair = task.make_pair(task.test_seeds[seed])
        start = sample_initial_pose(task, pair, np.random.default_rng(seed))
        Ta, Tb = hold_to_placement(task, pair, make_pose(translation=off) @ start.T_world_a,
                                   make_pose(translation=off) @ start.T_world_b)
        normal = 0 if task.mount == "wall" else 2  # B's support normal: world x (wall) or z (table)
        b_err = Tb[:3, 3] - start.T_world_b[:3, 3]
        assert abs(b_err[normal]) < 1e-9
        assert np.allclose(np.delete(b_err, normal), np.delete(off, normal), atol=1e-9)
        c = _centre(pair.a)
        a_err = (Ta[:3, :3] @ c + Ta[:3, 3]) - (start.T_world_a[:3, :3] @ c + start.T_world_a[:3, 3])
        on_stand = pair.rest_poses[start.rest_index].stand is not None
        assert abs(a_err[2] - (off[2] if on_stand else 0.0)) < 1e-9, (task_name, seed, a_err)
        assert np.allclose(a_err[:2], off[:2], atol=1e-9)


def test_the_refine_stage_holds_the_estimates_unless_told_not_to(monkeypatch):
    import simassembly.tasks.refinement as refinement

    task = get_task("plug")
    pair = task.make_pair(task.test_seeds[0])
    start = sample_initial_pose(task, pair, np.random.default_rng(0))
    seen = []
    monkeypatch.setattr(refinement, "hold_to_placement", lambda *a: seen.append(a) or (a[2], a[3]))
    est = refinement.RefinementInput(start.T_world_a, start.T_world_b)
    for prior in (True, False):
        out = refinement.refine_estimate(task, pair, est, refinement.RefinementConfig(placement_prior=prior))
        assert np.array_equal(out.T_world_a, start.T_world_a) and out.outline_turn is None
    assert len(seen) == 1  # on by default; off when the config says so
