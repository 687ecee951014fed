"""The gym API refuses bad input clearly: constructor arguments, actions (nothing reaches MuJoCo), occlusion."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco's import, which reads it

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from simassembly.envs import (  # noqa: E402
    JOINT_MAX_STEPS,
    JointAssemblyEnv,
    PoseAssemblyEnv,
    action_to_prediction,
    env_ids,
    shaped_reward,
)
from simassembly.errors import ActionError, ConfigError, SimAssemblyError  # noqa: E402


# ------------------------------------------------------------------ constructors (no scene is built)
@pytest.mark.parametrize("kwargs, words", [
    ({"split": "tset"}, "unknown split 'tset'; valid choices: test, train"),
    ({"n_points": 0}, "n_points=0: must be an integer >= 1"),
    ({"n_points": -5}, "n_points=-5"),
    ({"n_points": 1.5}, "n_points=1.5"),
    ({"n_points": True}, "n_points=True"),
    ({"n_points": "64"}, "n_points='64'"),
    ({"reward": "shaped"}, "unknown reward 'shaped'; valid choices: dense, sparse"),
    ({"render_mode": "human"}, "unknown render_mode 'human'; valid choices: rgb_array"),
])
@pytest.mark.parametrize("cls", [PoseAssemblyEnv, JointAssemblyEnv])
def test_bad_constructor_arguments(cls, kwargs, words):
    with pytest.raises(ConfigError) as exc:
        cls("cup", **kwargs)
    assert words in str(exc.value)


@pytest.mark.parametrize("kwargs, words", [
    ({"control_period": float("nan")}, "control_period=nan: must be a finite number > 0"),
    ({"control_period": float("inf")}, "control_period=inf"),
    ({"control_period": 0}, "control_period=0"),
    ({"control_period": -0.1}, "control_period=-0.1"),
    ({"control_period": 0.001}, "at least one control tick (0.01 s)"),
    ({"max_steps": 0}, "max_steps=0: must be an integer >= 1"),
    ({"max_steps": 2.5}, "max_steps=2.5"),
    ({"images": "yes"}, "images='yes': must be True or False"),
])
def test_bad_joint_env_arguments(kwargs, words):
    with pytest.raises(ConfigError) as exc:
        JointAssemblyEnv("cup", **kwargs)
    assert words in str(exc.value)


def test_unknown_task_and_registered_time_limits():
    with pytest.raises(ConfigError, match="unknown task 'nope'"):
        PoseAssemblyEnv("nope")
    for env_id in env_ids():
        # the pose envs end their one-step episodes themselves: no TimeLimit that would also truncate them
        assert gym.spec(env_id).max_episode_steps == (JOINT_MAX_STEPS if "Joint" in env_id else None)
    env = gym.make("simassembly/CupJoint-v0")  # a bad kwarg through gym.make is refused the same way
    assert env.spec.max_episode_steps == JOINT_MAX_STEPS
    env.close()
    with pytest.raises(ConfigError, match="unknown split"):
        gym.make("simassembly/CupJoint-v0", split="tset")


# ------------------------------------------------------------------ actions
def test_pose_action_quaternions():
    good = np.r_[0.4, 0.0, 0.1, 1, 0, 0, 0, 0.5, 0.1, 0.0, 0, 0, 0, 2.0]
    pred = action_to_prediction(good)
    assert np.allclose(pred.T_world_a[:3, 3], [0.4, 0, 0.1]) and np.allclose(pred.T_world_b[:3, :3] @ pred.T_world_b[:3, :3].T, np.eye(3))
    for i, value, words in [(3, None, "q_a = [0.0, 0.0, 0.0, 0.0] has norm 0"), (10, np.inf, "(q_b.w) = inf: not finite"),
                            (13, np.nan, "(q_b.z) = nan")]:
        bad = good.copy()
        if value is None:
            bad[3:7] = 0
        else:
            bad[i] = value
        with pytest.raises(ActionError) as exc:
            action_to_prediction(bad)
        assert words in str(exc.value) and isinstance(exc.value, ValueError)


BAD_JOINT = [
    (np.r_[np.nan, np.zeros(6)], "action[0] (q_target[0]) = nan: not finite"),
    (np.r_[np.zeros(5), np.inf, 0.0], "action[5] (q_target[5]) = inf"),
    (np.zeros(6), "shape (6,); expected (7,)"),
    (np.zeros((7, 1)), "shape (7, 1)"),
    (np.r_[7.0, np.zeros(6)], "action[0] (q_target[0]) = 7: outside the action space's bounds [-6.28319, 6.28319]"),
    (np.r_[np.zeros(6), 1.5], "action[6] (gripper) = 1.5: outside the action space's bounds [0, 1]"),
    (np.r_[np.zeros(6), -0.1], "(gripper) = -0.1"),
    ("0 0 0 0 0 0 0", "cannot be read as numbers"),
    (None, "shape (); expected (7,)"),
    (np.zeros(7) + 1j, "complex"),
]


@pytest.fixture(scope="module")
def joint_env():
    env = JointAssemblyEnv("cup", n_points=32)
    env.reset(seed=0)
    yield env
    env.close()


@pytest.mark.parametrize("action, words", BAD_JOINT, ids=[w[:24] for _, w in BAD_JOINT])
def test_a_bad_joint_action_never_reaches_mujoco(joint_env, action, words):
    d = joint_env._setup.scene.data
    before = (joint_env._steps, d.time, d.qpos.copy(), d.ctrl.copy())
    with pytest.raises(ActionError) as exc:
        joint_env.step(action)
    assert words in str(exc.value)
    assert (joint_env._steps, d.time) == before[:2] and np.array_equal(d.qpos, before[2]) and np.array_equal(d.ctrl, before[3])


@pytest.fixture(scope="module")
def pose_env():
    env = PoseAssemblyEnv("cup", n_points=32)
    obs, _ = env.reset(seed=0)
    assert obs["visible_a"] == 1 and obs["visible_b"] == 1 and env.observation_space.contains(obs)
    yield env
    env.close()


@pytest.mark.parametrize("action, words", [
    (np.full(14, np.nan), "(p_a.x) = nan: not finite"),
    (np.zeros(13), "shape (13,); expected (14,)"),
    (np.r_[np.zeros(3), 1, 0, 0, 0, 0.5, 0, 0, 0, 0, 0, 0], "q_b = [0.0, 0.0, 0.0, 0.0] has norm 0"),
    (np.r_[2.0, np.zeros(13)], "(p_a.x) = 2: outside the action space's bounds [-1, 1]"),
    (np.r_[np.zeros(3), np.inf, np.zeros(10)], "(q_a.w) = inf"),
])
def test_a_bad_pose_action_leaves_the_episode(pose_env, action, words):
    setup = pose_env._setup
    t = setup.scene.data.time
    with pytest.raises(ActionError) as exc:
        pose_env.step(action)
    assert words in str(exc.value)
    assert pose_env._setup is setup and setup.scene.data.time == t  # the trial is still there to be played


def test_shaped_reward():
    assert shaped_reward(0.0, 0.0, True) == 1.0
    assert shaped_reward(0.0, 0.0, False) == 0.0
    assert shaped_reward(0.05, math.pi / 2, False) == pytest.approx(-0.5)
    assert shaped_reward(5.0, 9.0, False) == -1.0 and shaped_reward(float("nan"), 0.0, False) == -1.0


def test_an_object_hidden_from_every_camera_keeps_its_last_cloud(joint_env):
    """Runs last on the shared env: it moves A out of every camera's view."""
    env = joint_env
    s = env._setup.scene
    hold = np.r_[s.data.qpos[s.robot_ids.arm_qpos_adr], 0.0]
    obs, *_ = env.step(hold)
    assert obs["visible_a"] == 1
    seen = obs["cloud_a"].copy()
    adr = s.model.jnt_qposadr[s.model.body_jntadr[s.body_a]]
    s.data.qpos[adr: adr + 3] = [50.0, 50.0, 1.0]  # far outside every frustum, touching nothing
    mujoco.mj_forward(s.model, s.data)
    obs, reward, terminated, truncated, info = env.step(hold)  # no exception out of step()
    assert env.observation_space.contains(obs)
    assert obs["visible_a"] == 0 and obs["visible_b"] == 1 and np.array_equal(obs["cloud_a"], seen)
    # 50 m away is out of the workspace: the episode ends there, with the last observation still well formed
    assert reward == 0.0 and terminated and not truncated and info["failure"] == "left_workspace" and not info["is_success"]


def test_nothing_simulates_after_the_episode_is_truncated():
    env = JointAssemblyEnv("cup", n_points=32, max_steps=2)
    try:
        env.reset(seed=0)
        hold = np.concatenate([env._setup.scene.data.qpos[env._setup.scene.robot_ids.arm_qpos_adr], [0.0]])
        assert env.step(hold)[3] is False
        *_, terminated, truncated, _ = env.step(hold)
        assert truncated and not terminated
        t = env._setup.scene.data.time
        with pytest.raises(SimAssemblyError, match=r"the episode is over \(truncated at step 2\): call reset"):
            env.step(hold)
        assert env._setup.scene.data.time == t  # not one more physics step
        env.reset(seed=1)  # a new episode steps again
        assert env.step(hold)[3] is False
    finally:
        env.close()
