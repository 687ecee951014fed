"""The dm_env environment passes dm_env's own conformance tests (EnvironmentTestMixin) and ends episodes as dm_env
defines: LAST with discount 0 on termination, 1 on truncation, and a step after LAST starting the next trial."""

from __future__ import annotations

import os
import unittest

os.environ.setdefault("MUJOCO_GL", "egl")

import dm_env  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from dm_env import test_utils  # noqa: E402

from simassembly.dm_envs import AssemblyDmEnv  # noqa: E402
from simassembly.errors import ConfigError  # noqa: E402


@pytest.mark.slow
class AssemblyDmEnvConformance(test_utils.EnvironmentTestMixin, unittest.TestCase):
    def make_object_under_test(self):
        return AssemblyDmEnv("bread", seed=0, obs_mode="state", max_steps=5)

    def make_action_sequence(self):  # 12 steps of a 5-step episode: LAST, then a new episode, as dm_env wants tested
        rng = np.random.default_rng(0)
        spec = self.environment.action_spec()
        for _ in range(12):
            yield rng.uniform(spec.minimum, spec.maximum).astype(spec.dtype)


@pytest.mark.slow
def test_episodes_end_and_restart_as_dm_env_defines():
    env = AssemblyDmEnv("bread", seed=3, obs_mode="state", max_steps=2)
    try:
        first = env.reset()
        assert first.first() and first.reward is None
        hold = np.concatenate([first.observation["qpos"], [0.0]]).astype(np.float32)
        mid = env.step(hold)
        assert mid.mid() and mid.discount == 1.0
        last = env.step(hold)
        assert last.last() and last.discount == 1.0  # truncated at the step limit: the value goes on
        again = env.step(hold)
        assert again.first() and env._env._setup.seed == 4  # the next trial
    finally:
        env.close()


def test_specs_follow_the_gym_spaces_and_bad_seeds_are_refused():
    env = AssemblyDmEnv("bread", obs_mode="state", control_mode="ee_delta")
    try:
        spec = env.action_spec()
        assert spec.shape == (7,) and np.allclose(spec.maximum[:3], 0.02) and isinstance(env.observation_spec(), dict)
        assert isinstance(env.observation_spec()["pose_a"], dm_env.specs.BoundedArray)
        assert type(env.observation_spec()["qvel"]) is dm_env.specs.Array  # unbounded
    finally:
        env.close()
    with pytest.raises(ConfigError, match="seed=-1"):
        AssemblyDmEnv("bread", seed=-1)
