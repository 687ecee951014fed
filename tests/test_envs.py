"""gymnasium: every registered environment passes check_env; seeding goes through reset(seed=...)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from simassembly.envs import env_ids
from simassembly.eval.trial import ground_truth
from simassembly.geometry import matrix_to_quat_wxyz
from simassembly.tasks import task_names


def test_every_task_has_both_envs():
    ids = set(env_ids())
    for name in task_names():
        assert f"simassembly/{name.capitalize()}-v0" in ids and f"simassembly/{name.capitalize()}Joint-v0" in ids
    assert ids <= set(gym.registry)


@pytest.mark.slow
@pytest.mark.parametrize("env_id", env_ids())
def test_check_env(env_id):
    kwargs = {"n_points": 64} if "Joint" in env_id else {"n_points": 128}
    env = gym.make(env_id, **kwargs).unwrapped
    check_env(env, skip_render_check=True)
    env.close()


@pytest.mark.slow
def test_pose_env_with_true_poses_succeeds_and_seeding_repeats():
    env = gym.make("simassembly/Bread-v0", n_points=128).unwrapped
    obs1, info1 = env.reset(seed=5)
    truth = ground_truth(env._setup.scene)
    action = np.concatenate([truth.T_world_a[:3, 3], matrix_to_quat_wxyz(truth.T_world_a[:3, :3]),
                             truth.T_world_b[:3, 3], matrix_to_quat_wxyz(truth.T_world_b[:3, :3])])
    _, reward, terminated, _, info = env.step(action)
    assert reward == 1.0 and terminated, info["result"]["failure"]
    obs2, info2 = env.reset(seed=5)
    assert info1 == info2 and np.array_equal(obs1["cloud_a"], obs2["cloud_a"])
    env.close()
