"""Every registered family, in dm_control's manner: parametrised over the registry, so a new family is tested for free.

For each task file: its family is registered and typed, a scene builds and steps, an oracle trial
assembles it (slow), and the assembled pose displaced or turned fails the family's own check.
"""

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from simassembly.errors import ConfigError, UnknownNameError
from simassembly.eval.checks import check_assembly
from simassembly.families import Family, NoCriteria, family_names, get_family, register_family
from simassembly.geometry import axis_angle_to_matrix, make_pose, rot_z
from simassembly.policies import make_policy
from simassembly.seeding import trial_rng
from simassembly.sim.scene import build_scene
from simassembly.tasks import get_task, task_names

TASKS = task_names()


def _world_b(task):
    if task.mount == "wall":
        return make_pose(rot_z(math.pi / 2), [task.initial_pose.wall_x, 0.0, 0.2])
    return make_pose(rot_z(0.4), [0.55, -0.2, 0.0])


@pytest.mark.parametrize("name", TASKS)
def test_family_is_registered_and_typed(name):
    task = get_task(name)
    fam = get_family(task.family)
    assert task.family in family_names() and fam.name == task.family
    assert dataclasses.is_dataclass(fam.Features) and dataclasses.is_dataclass(fam.Criteria)
    assert isinstance(task.success.criteria, fam.Criteria)
    assert list(task.shape_ranges) == list(fam.shape_keys)


@pytest.mark.parametrize("name", TASKS)
def test_scene_builds_and_steps(name):
    task = get_task(name)
    scene = build_scene(task, task.make_pair(task.test_seeds[0]), trial_rng(0))
    mujoco.mj_step(scene.model, scene.data, nstep=200)
    assert np.all(np.isfinite(scene.data.qpos))


@pytest.mark.parametrize("name", TASKS)
def test_displaced_assembled_pose_fails_its_check(name):
    task = get_task(name)
    pair = task.make_pair(task.test_seeds[0])
    Tb = _world_b(task)
    assert check_assembly(Tb, Tb, pair, task).success
    centre = pair.a.mesh.bounds.mean(0)
    for d in np.eye(3) * 0.02:  # 20 mm along each axis of B's frame
        Ta = Tb @ make_pose(translation=d)
        assert not check_assembly(Ta, Tb, pair, task).success, d
    sym = pair.symmetry_a
    for axis in np.eye(3):  # 15 deg about each axis through A's centre, unless A is symmetric about it
        if sym.continuous_axis is not None and abs(float(np.dot(sym.continuous_axis, axis))) > 0.99:
            continue
        R = axis_angle_to_matrix(axis, math.radians(15.0))
        Ta = Tb @ make_pose(R, centre - R @ centre)
        assert not check_assembly(Ta, Tb, pair, task).success, axis


@pytest.mark.slow
@pytest.mark.parametrize("name", TASKS)
def test_oracle_trial_assembles(name):
    from simassembly.eval.trial import run_trial

    r = run_trial(get_task(name), make_policy("oracle"), 0)
    assert r.success, (r.failure, r.detail)


def test_unknown_family_lists_the_registered_ones():
    with pytest.raises(UnknownNameError) as e:
        get_family("teapot")
    assert "'teapot'" in str(e.value) and all(n in str(e.value) for n in family_names())


def test_a_family_without_its_predicate_cannot_register():
    class NoCheck(Family):
        name = "nocheck"
        shape_keys = ("size",)
        Features = NoCriteria

        def generate(self, params, shape_seed):  # pragma: no cover - never called
            raise NotImplementedError

    with pytest.raises(ConfigError, match="does not implement check"):
        register_family(NoCheck)
    assert "nocheck" not in family_names()


def test_a_family_needs_distinct_shape_keys_and_dataclasses():
    class Twice(Family):
        name = "twice"
        shape_keys = ("size", "size")
        Features = NoCriteria

        def generate(self, params, shape_seed):  # pragma: no cover
            raise NotImplementedError

        def check(self, T_b_a, pair, criteria):  # pragma: no cover
            return None

    with pytest.raises(ConfigError, match="distinct"):
        register_family(Twice)
    Twice.shape_keys = ("size",)
    Twice.Features = dict
    with pytest.raises(ConfigError, match="Features"):
        register_family(Twice)
