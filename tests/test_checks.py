"""The success check is not vacuous: assembled passes, a 20 mm / 15 deg displacement fails, A on the table fails."""

import math

import numpy as np
import pytest

from simassembly.eval.checks import check_assembly
from simassembly.geometry import axis_angle_to_matrix, make_pose, rot_z
from simassembly.tasks import get_task, task_names


def _pair(name):
    task = get_task(name)
    return task, task.make_pair(task.test_seeds[0])


def _world_b(task):
    if task.mount == "wall":
        return make_pose(rot_z(math.pi / 2), [task.initial_pose.wall_x, 0.0, 0.2])
    return make_pose(rot_z(0.4), [0.55, -0.2, 0.0])


@pytest.mark.parametrize("name", task_names())
def test_canonical_assembled_state_passes(name):
    task, pair = _pair(name)
    Tb = _world_b(task)
    res = check_assembly(Tb, Tb, pair, task)
    assert res.success, res
    assert res.t_err == 0.0 and res.r_err < 1e-7


DIRECTIONS = [np.array(v, float) for v in ([1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1], [1, 1, 0], [-1, 0, 1])]


@pytest.mark.parametrize("name", task_names())
@pytest.mark.parametrize("k", range(len(DIRECTIONS)))
def test_20mm_displacement_fails(name, k):
    task, pair = _pair(name)
    Tb = _world_b(task)
    d = DIRECTIONS[k] / np.linalg.norm(DIRECTIONS[k])
    Ta = Tb @ make_pose(translation=0.020 * d)  # displaced in B's canonical frame
    res = check_assembly(Ta, Tb, pair, task)
    assert not res.success, f"{name}: 20 mm along {d} passed"


@pytest.mark.parametrize("name", task_names())
@pytest.mark.parametrize("axis", ([1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 1, 1]))
def test_15deg_tilt_fails(name, axis):
    task, pair = _pair(name)
    Tb = _world_b(task)
    R = axis_angle_to_matrix(axis, math.radians(15))
    # turn about A's mesh centre so the check sees the rotation, not a lever-arm shift
    c = pair.a.mesh.bounds.mean(0)
    Ta = Tb @ make_pose(R, c - R @ c)
    if pair.symmetry_a.rotation_error(R, np.eye(3)) < math.radians(1):
        pytest.skip("this rotation is a symmetry of A")
    res = check_assembly(Ta, Tb, pair, task)
    assert not res.success, f"{name}: 15 deg about {axis} passed"


@pytest.mark.parametrize("name", task_names())
def test_a_resting_on_its_support_fails(name):
    task, pair = _pair(name)
    Tb = _world_b(task)
    T_support = make_pose(rot_z(0.3), [0.45, 0.2, 0.0])
    Ta = T_support @ pair.rest_poses[0].T_support_a
    res = check_assembly(Ta, Tb, pair, task)
    assert not res.success and res.failure is not None
