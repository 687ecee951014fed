"""One test over every task in tasks/: builds, resets, steps, no NaN (a new task is tested for free)."""

import mujoco
import numpy as np
import pytest

from simassembly.eval.trial import trial_rng
from simassembly.sim import robot
from simassembly.sim.scene import build_scene, export_scene
from simassembly.tasks import get_task, task_names


@pytest.mark.parametrize("name", task_names())
def test_scene_builds_resets_and_steps(name):
    task = get_task(name)
    pair = task.make_pair(task.test_seeds[0])
    scene = build_scene(task, pair, trial_rng(0))
    m, d = scene.model, scene.data
    for cam in ("cam_left", "cam_right"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, cam) >= 0
    Ta0, Tb0 = scene.pose_a(), scene.pose_b()
    # objects were settled at build: they rest where the scene put them
    assert np.linalg.norm(Ta0[:3, 3] - scene.initial.T_world_a[:3, 3]) < 0.01
    assert np.linalg.norm(Tb0[:3, 3] - scene.initial.T_world_b[:3, 3]) < 0.01
    mujoco.mj_step(m, d, nstep=500)  # 1 s holding home
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    assert np.linalg.norm(scene.pose_a()[:3, 3] - Ta0[:3, 3]) < 0.003
    assert np.abs(d.qpos[scene.robot_ids.arm_qpos_adr] - robot.HOME_QPOS).max() < 0.01
    mujoco.mj_resetData(m, d)
    mujoco.mj_step(m, d, nstep=10)
    assert np.all(np.isfinite(d.qpos))


def test_same_seed_same_scene():
    task = get_task("bread")
    pair = task.make_pair(task.test_seeds[0])
    a = build_scene(task, pair, trial_rng(3))
    b = build_scene(task, pair, trial_rng(3))
    c = build_scene(task, pair, trial_rng(4))
    assert np.array_equal(a.data.qpos, b.data.qpos)
    assert not np.allclose(a.initial.T_world_b, c.initial.T_world_b)


def test_export_is_self_contained(tmp_path):
    task = get_task("plug")
    pair = task.make_pair(task.test_seeds[0])
    scene = build_scene(task, pair, trial_rng(1), settle_s=0.0)
    path = export_scene(scene, tmp_path / "out")
    moved = tmp_path / "moved"
    (tmp_path / "out").rename(moved)  # nothing outside the folder is needed
    m = mujoco.MjModel.from_xml_path(str(moved / path.name))
    assert m.nbody == scene.model.nbody and m.ngeom == scene.model.ngeom
    # the keyframe is the trial's start: the arm at home, the objects where the trial placed them
    assert m.nkey == 1 and mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_KEY, 0) == "trial_start"
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    assert np.allclose(d.qpos, scene.data.qpos, atol=1e-9) and np.allclose(d.ctrl, scene.data.ctrl, atol=1e-9)
