"""gymnasium: every registered environment passes check_env, survives random actions and succeeds only as a
trial does (released, settled, checked); seeding goes through reset(seed=...)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco's import, which reads it

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

from simassembly.envs import JointAssemblyEnv, env_ids  # noqa: E402
from simassembly.errors import ConfigError  # noqa: E402
from simassembly.eval.trial import ground_truth  # noqa: E402
from simassembly.geometry import matrix_to_quat_wxyz  # noqa: E402
from simassembly.tasks import task_names  # noqa: E402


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
def test_a_pose_episode_terminates_and_is_not_also_truncated():
    env = gym.make("simassembly/Cup-v0", n_points=32, sensor="ideal")  # with gym.make's wrappers
    env.reset(seed=0)
    _, _, terminated, truncated, _ = env.step(env.action_space.sample())
    assert terminated and not truncated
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


@pytest.mark.slow
@pytest.mark.parametrize("env_id", env_ids())
def test_random_action_rollouts_stay_in_their_spaces(env_id):
    """Random actions: no exception, every observation in its space. 200 steps of a joint env; a pose-level
    step is a whole robot trial (0.6-1.6 s here), so the pose envs take 50, which keeps CI near 20 minutes; their
    resets scan with the exact render (a realistic scan with its extrinsic refinement is ~1.5 s more per reset; the
    default sensor's observations are checked by test_the_default_sensor_observation_is_in_its_space)."""
    env = gym.make(env_id, n_points=32, **({} if "Joint" in env_id else {"sensor": "ideal"}))
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    for i in range(200 if "Joint" in env_id else 50):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs), (i, info)
        assert np.isfinite(reward) and isinstance(info["is_success"], bool)
        if terminated or truncated:
            obs, _ = env.reset(seed=i + 1)
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["simassembly/Plug-v0", "simassembly/CupJoint-v0"])
def test_the_default_sensor_observation_is_in_its_space(env_id):
    """The envs scan as run does (the shared default sensor): the noisy, refined clouds fit the observation space."""
    from simassembly.sim.sensor import DEFAULT_SENSOR, get_sensor

    env = gym.make(env_id, n_points=64)
    assert env.unwrapped.sensor == get_sensor(DEFAULT_SENSOR)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs) and obs["visible_a"] == 1 and np.abs(obs["cloud_a"]).sum() > 0
    env.close()


@pytest.mark.slow
def test_joint_success_needs_release_and_settling():
    """A placed assembled on B is no success while the gripper is closed, and one only after settle_s open."""
    env = JointAssemblyEnv("cup", n_points=32)
    env.reset(seed=0)
    s = env._setup.scene
    T = s.pose_b()
    adr = s.model.jnt_qposadr[s.model.body_jntadr[s.body_a]]
    s.data.qpos[adr: adr + 7] = np.r_[T[:3, 3], matrix_to_quat_wxyz(T[:3, :3])]  # assembled: T_world_a = T_world_b
    s.data.qvel[s.model.jnt_dofadr[s.model.body_jntadr[s.body_a]]:][:6] = 0.0
    mujoco.mj_forward(s.model, s.data)
    q = s.data.qpos[s.robot_ids.arm_qpos_adr].copy()
    for _ in range(15):  # 1.5 s with the gripper closed: the pose is right, but A is not released
        _, reward, terminated, _, info = env.step(np.r_[q, 1.0])
        assert reward == 0.0 and not terminated and not info["is_success"]
    assert info["failure"] == "not_released"
    steps = 0
    while steps < 40:
        _, reward, terminated, _, info = env.step(np.r_[q, 0.0])
        steps += 1
        if terminated:
            break
    assert info["is_success"] and reward == 1.0
    assert steps * env.control_period >= env.task.success.settle_time  # the full check held for settle_s first
    env.close()


@pytest.mark.slow
def test_an_object_off_the_table_ends_the_joint_episode():
    """A knocked off the table: the next step terminates with left_workspace instead of running on."""
    from simassembly.envs import left_workspace

    env = JointAssemblyEnv("cup", n_points=32)
    env.reset(seed=0)
    s = env.unwrapped._setup.scene
    assert left_workspace(s) is None
    s.data.qpos[s.a_qpos_adr:s.a_qpos_adr + 3] = [0.3, 0.0, -0.6]  # on the floor, below the table
    hold = np.concatenate([s.data.qpos[s.robot_ids.arm_qpos_adr], [0.0]]).astype(np.float32)
    _, reward, terminated, truncated, info = env.step(hold)
    assert terminated and not truncated and info["failure"] == "left_workspace" and info["left_workspace"] == "A"
    assert reward == 0.0 and not info["is_success"]
    env.close()


# ----------------------------------------------------------------------------- observation modes
@pytest.mark.slow
@pytest.mark.parametrize("obs_mode", ["state", "rgbd"])
def test_check_env_passes_for_every_observation_mode(obs_mode):
    env = gym.make("simassembly/BreadJoint-v0", obs_mode=obs_mode, n_points=32).unwrapped
    check_env(env, skip_render_check=True)
    env.close()


def test_the_state_mode_observes_the_true_poses_and_scans_nothing():
    env = JointAssemblyEnv("cup", obs_mode="state")
    try:
        obs, _ = env.reset(seed=0)
        assert set(obs) == {"qpos", "qvel", "gripper_gap", "pose_a", "pose_b"} and obs in env.observation_space
        truth = ground_truth(env._setup.scene)
        assert np.allclose(obs["pose_a"][:3], truth.T_world_a[:3, 3])
        q = matrix_to_quat_wxyz(truth.T_world_b[:3, :3])
        assert np.allclose(np.abs(obs["pose_b"][3:] @ q), 1.0)  # the same rotation (q and -q are one)
    finally:
        env.close()
    with pytest.raises(ConfigError, match="obs_mode"):
        JointAssemblyEnv("cup", obs_mode="pixels")


@pytest.mark.slow
def test_rgbd_depth_back_projected_with_its_calibration_lands_on_the_table():
    """K and T_world_cam in OpenCV's convention: the depth pixels, back-projected, put the table top at z = 0."""
    env = JointAssemblyEnv("cup", obs_mode="rgbd", sensor="ideal")
    try:
        obs, _ = env.reset(seed=0)
        assert obs in env.observation_space and obs["rgb"].dtype == np.uint8 and obs["rgb"].max() > 0
        for depth, K, T in zip(obs["depth"], obs["intrinsics"], obs["extrinsics"], strict=True):
            v, u = np.nonzero(depth > 0)
            z = depth[v, u].astype(float)
            p_cam = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
            p_world = p_cam @ T[:3, :3].T + T[:3, 3]
            on_table = np.abs(p_world[:, 2]) < 0.002
            assert on_table.mean() > 0.3, on_table.mean()  # the table fills much of each view: a wrong K or
            # a camera frame flipped the wrong way would tilt or scatter its plane off z = 0
    finally:
        env.close()


@pytest.mark.slow
def test_a_vector_env_of_the_joint_env_steps_its_copies_apart():
    envs = gym.vector.SyncVectorEnv([lambda: JointAssemblyEnv("bread", obs_mode="state")] * 2)
    try:
        obs, info = envs.reset(seed=[0, 1])
        assert obs["pose_a"].shape == (2, 7) and not np.allclose(obs["pose_a"][0], obs["pose_a"][1])
        envs.action_space.seed(0)
        for _ in range(3):
            obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
            assert reward.shape == (2,) and obs["qpos"].shape == (2, 6) and not (terminated & truncated).any()
    finally:
        envs.close()


# ----------------------------------------------------------------------------- end-effector control
def test_an_ee_delta_step_moves_the_tcp_by_what_it_asks():
    from scipy.spatial.transform import Rotation

    env = JointAssemblyEnv("bread", obs_mode="state", control_mode="ee_delta", control_period=0.3)
    try:
        env.reset(seed=0)
        s = env._setup.scene
        tcp = s.robot_ids.tcp_site
        p0, R0 = s.data.site_xpos[tcp].copy(), s.data.site_xmat[tcp].reshape(3, 3).copy()
        *_, info = env.step(np.array([0.02, -0.01, 0.02, 0.0, 0.0, 0.2, 0.0]))  # the space's bounds are inside it
        assert info["ik_failed"] is False
        assert np.allclose(s.data.site_xpos[tcp] - p0, [0.02, -0.01, 0.02], atol=1e-3)
        turn = Rotation.from_matrix(s.data.site_xmat[tcp].reshape(3, 3) @ R0.T).as_rotvec()
        assert np.allclose(turn, [0.0, 0.0, 0.2], atol=0.01)
    finally:
        env.close()
    with pytest.raises(ConfigError, match="control_mode"):
        JointAssemblyEnv("bread", control_mode="torque")


@pytest.mark.slow
def test_an_unreachable_ee_delta_holds_the_arm_and_says_so():
    env = JointAssemblyEnv("bread", obs_mode="state", control_mode="ee_delta", control_period=0.1, max_steps=200)
    try:
        env.reset(seed=0)
        failed = None
        for i in range(150):  # straight out along +x, 2 cm a step: past the UR5e's reach well before 150 steps
            *_, terminated, truncated, info = env.step(np.array([0.02, 0, 0, 0, 0, 0, 0.0]))
            if info["ik_failed"]:
                failed = i
                break
            assert not (terminated or truncated)
        assert failed is not None
        s = env._setup.scene
        q = s.data.qpos[s.robot_ids.arm_qpos_adr].copy()
        env.step(np.array([0.02, 0, 0, 0, 0, 0, 0.0]))
        assert np.allclose(s.data.qpos[s.robot_ids.arm_qpos_adr], q, atol=0.02)  # held, not flung
    finally:
        env.close()


@pytest.mark.slow
def test_check_env_passes_for_ee_delta_control():
    env = gym.make("simassembly/PlugJoint-v0", obs_mode="state", control_mode="ee_delta").unwrapped
    check_env(env, skip_render_check=True)
    env.close()
