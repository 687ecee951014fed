"""gymnasium environments over the trial pipeline, registered per task on import.

    import gymnasium as gym, simassembly.envs
    env = gym.make("simassembly/Bread-v0")        # pose level
    env = gym.make("simassembly/BreadJoint-v0")   # joint level

Pose level (``<Task>-v0``): one step per trial. ``reset(seed=s)`` builds trial
``s`` (as ``python -m simassembly.run`` would) and returns the camera clouds
``{"cloud_a", "cloud_b"}`` (N,3) [m] with ``{"visible_a", "visible_b"}`` (1 when
some camera sees the object; a hidden object's cloud is all zeros). The action
is the predicted pose of each object as ``[p_a (3) [m], q_a (4, wxyz), p_b (3)
[m], q_b (4, wxyz)]``, all in [-1, 1]: the estimated body pose ``T_world_X =
inv(M_X)`` (quaternions are normalised; a zero quaternion is refused). The step
plans, executes, settles and checks exactly as a trial does
(:func:`simassembly.eval.checks.check_trial`: released, at rest, pose within
tolerance, the family's predicate); reward 1.0 on success, else 0.0; the episode
ends; ``info`` holds the trial's result.

Joint level (``<Task>Joint-v0``): action ``[q_target (6) [rad], gripper (1) in
[0, 1] = open..closed]`` held for ``control_period`` [s]; observation
``{"qpos", "qvel", "gripper_gap", "cloud_a", "cloud_b", "visible_a", "visible_b"}``
(clouds rescanned at each step, smaller renders; an object the arm hides from
every camera keeps its last seen cloud, zeros before it was ever seen, and its
``visible_*`` flag is 0), plus ``image`` (H,W,3) uint8 from ``cam_left`` with
``images=True``. ``obs_mode`` chooses what besides the arm's state is observed: ``"pointcloud"`` (the default:
the clouds above), ``"state"`` (``pose_a``, ``pose_b``: each object's true pose ``[x, y, z [m], qw, qx, qy, qz]``,
no scan at all) or ``"rgbd"`` (per scan camera, stacked: ``rgb`` (C,H,W,3) uint8, ``depth`` (C,H,W) float32 [m]
as the sensor measures it, 0 where it returns nothing, ``intrinsics`` ``K`` (C,3,3) [px] and ``extrinsics``
``T_world_cam`` (C,4,4) [m], both in OpenCV's convention). ``control_mode="ee_delta"`` replaces the joint targets
with ``[dx, dy, dz [m], drx, dry, drz [rad], gripper]``: the TCP moved by ``d*`` in the world frame and turned by the
rotation vector ``dr*`` about itself (at most 2 cm and 0.2 rad a step), solved to joint targets by mink from the
arm's joints now; a target IK cannot reach (or that would put the gripper into the table) holds the arm and sets
``info["ik_failed"]``. Success is the suite's own: :func:`check_trial` (pads open wider
than A's widest grasp and clear of A, A at rest, pose and predicate) passing at
the end of every step for the task's ``settle_s`` of simulated time. Reward 1.0
and termination then; an object that leaves the workspace (off the table, :func:`left_workspace`) or physics
that goes unstable also terminates the episode (``info["failure"]``); truncated after ``max_steps`` (also
registered as ``max_episode_steps``, so the standard ``TimeLimit`` wrapper applies); never both.

Both scan with the shared default sensor (``sim/sensor.py``, ``DEFAULT_SENSOR``: the same as ``run`` and
``run_trial``); ``sensor="ideal"`` (any preset) and ``sensor_noise_scale=K`` choose another. The joint level's
per-step scans skip the cameras' extrinsic refinement, which registers on the still workcell.

``reward="dense"`` (both levels) adds a shaped reward: 1.0 on success, else
``-(min(t_err / 0.1 m, 1) + min(r_err / pi, 1)) / 2`` in [-1, 0] from A's error
relative to B. Bad input never reaches MuJoCo: a constructor argument out of range
is a :class:`~simassembly.errors.ConfigError`, a malformed action (shape, dtype,
NaN/Inf, out of the action space's bounds, zero quaternion) an
:class:`~simassembly.errors.ActionError` (a ``ValueError``) that leaves the
episode as it was.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from .control.executor import Executor, ExecutorConfig
from .errors import ActionError, ConfigError, InfrastructureError, SimAssemblyError, UnknownNameError
from .eval.checks import check_trial
from .eval.trial import SPLITS, Estimate, execute_prediction, setup_trial
from .geometry import make_pose, matrix_to_quat_wxyz, quat_wxyz_to_matrix
from .policies.base import PosePrediction
from .seeding import scan_rng
from .sim import robot
from .sim.perception import CameraConfig, Scanner, camera_intrinsics, camera_matrix_cv, camera_pose_cv, shared_renderer
from .sim.sensor import DEFAULT_SENSOR, get_sensor, sense
from .tasks import get_task, task_names

MAX_SEED = 2**31 - 1
REWARDS = ("sparse", "dense")
RENDER_MODES = ("rgb_array",)
JOINT_MAX_STEPS = 300  # default episode length of the joint level (also its registered max_episode_steps)
MIN_QUAT_NORM = 1e-6
POSE_ACTION_NAMES = tuple(f"{v}_{o}.{c}" for o in "ab" for v, cs in (("p", "xyz"), ("q", "wxyz")) for c in cs)
JOINT_ACTION_NAMES = tuple(f"q_target[{i}]" for i in range(6)) + ("gripper",)
OBS_MODES = ("pointcloud", "state", "rgbd")  # the joint level's observations; pointcloud: what the pose policies see
CONTROL_MODES = ("joint", "ee_delta")  # joint targets, or a TCP displacement solved to joint targets by mink
EE_DELTA_MAX = (0.02, 0.2)  # [m], [rad] the largest TCP translation and rotation one ee_delta step may ask for
EE_ACTION_NAMES = ("dx", "dy", "dz", "drx", "dry", "drz", "gripper")


def _cloud_space(n: int) -> spaces.Box:
    return spaces.Box(low=-10.0, high=10.0, shape=(n, 3), dtype=np.float32)


_POSE_LOW = np.array([-10.0] * 3 + [-1.0] * 4)  # a body pose as [x, y, z [m], qw, qx, qy, qz] (world frame)
_POSE_HIGH = np.array([10.0] * 3 + [1.0] * 4)


def _pose_space() -> spaces.Box:
    """A body pose as ``[x, y, z [m], qw, qx, qy, qz]`` (world frame)."""
    return spaces.Box(low=_POSE_LOW, high=_POSE_HIGH, dtype=np.float64)


def _pose_vector(T: np.ndarray) -> np.ndarray:
    """``[x, y, z, qw, qx, qy, qz]`` of a 4x4 pose, clipped into :func:`_pose_space` (a flung object stays inside it)."""
    return np.clip(np.concatenate([T[:3, 3], matrix_to_quat_wxyz(T[:3, :3])]), _POSE_LOW, _POSE_HIGH)


# ------------------------------------------------------------------ validation
def _positive_int(name: str, v: object) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
        raise ConfigError(f"{name}={v!r}: must be an integer >= 1")
    return int(v)


def _positive_float(name: str, v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating) \
            or not math.isfinite(float(v)) or float(v) <= 0:
        raise ConfigError(f"{name}={v!r}: must be a finite number > 0")
    return float(v)


def _common_args(split: str, render_mode: str | None, reward: str) -> None:
    if split not in SPLITS:
        raise UnknownNameError("split", split, SPLITS)
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise UnknownNameError("render_mode", render_mode, RENDER_MODES)
    if reward not in REWARDS:
        raise UnknownNameError("reward", reward, REWARDS)


def validate_action(action: Any, space: spaces.Box, names: tuple[str, ...]) -> np.ndarray:
    """``action`` as a float64 array of the space's shape, finite and within its bounds, else an ActionError
    that names the first bad component (``names``) and its valid range."""
    try:
        raw = np.asarray(action)
        if raw.dtype.kind == "c":  # numpy would drop the imaginary part with only a warning
            raise ActionError(f"action has complex dtype {raw.dtype}; expected real numbers")
        a = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ActionError):
            raise
        raise ActionError(f"action {action!r:.80} cannot be read as numbers ({exc}); expected {space.shape[0]} "
                          f"floats: {', '.join(names)}") from None
    if a.shape != space.shape:
        raise ActionError(f"action has shape {a.shape}; expected {space.shape}: {', '.join(names)}")
    bad = np.flatnonzero(~np.isfinite(a))
    if len(bad):
        i = int(bad[0])
        raise ActionError(f"action[{i}] ({names[i]}) = {a[i]}: not finite; every component must be a finite number")
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    cast = a.astype(space.dtype)  # compared as the space stores its bounds: 0.02 is inside a float32 bound of 0.02
    out = np.flatnonzero((cast < space.low) | (cast > space.high))
    if len(out):
        i = int(out[0])
        raise ActionError(f"action[{i}] ({names[i]}) = {a[i]:.6g}: outside the action space's bounds "
                          f"[{low[i]:.6g}, {high[i]:.6g}]")
    return a


def action_to_prediction(action: np.ndarray) -> PosePrediction:
    """Flat pose action (14,) -> PosePrediction (``M_X = inv(T_world_X)``); ActionError for a bad one."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ActionError(f"pose action cannot be read as numbers: {exc}") from None
    if a.shape != (14,):
        raise ActionError(f"pose action has shape {a.shape}; expected (14,): {', '.join(POSE_ACTION_NAMES)}")
    if not np.isfinite(a).all():
        i = int(np.flatnonzero(~np.isfinite(a))[0])
        raise ActionError(f"pose action[{i}] ({POSE_ACTION_NAMES[i]}) = {a[i]}: not finite")
    poses = []
    for off, obj in ((0, "a"), (7, "b")):
        q = a[off + 3: off + 7]
        n = float(np.linalg.norm(q))
        if n < MIN_QUAT_NORM:  # no rotation can be read from it: refuse rather than guess identity
            raise ActionError(f"quaternion q_{obj} = {q.tolist()} has norm {n:.3g}; a pose needs a non-zero "
                              "quaternion (w, x, y, z), which is then normalised")
        poses.append(make_pose(quat_wxyz_to_matrix(q / n), a[off: off + 3]))
    inv = [np.linalg.inv(T) for T in poses]
    return PosePrediction(m_a=inv[0], m_b=inv[1])


def shaped_reward(t_err: float, r_err: float, success: bool) -> float:
    """The dense reward: 1.0 on success, else -(min(t_err / 0.1 m, 1) + min(r_err / pi, 1)) / 2 in [-1, 0]."""
    if success:
        return 1.0
    if not (math.isfinite(t_err) and math.isfinite(r_err)):
        return -1.0
    return -0.5 * (min(t_err / 0.1, 1.0) + min(r_err / math.pi, 1.0))


class _Clouds:
    """Camera clouds with a visibility flag per object: a hidden object keeps its last seen cloud (zeros before)."""

    def __init__(self, n_points: int):
        self.last = [np.zeros((n_points, 3), np.float32), np.zeros((n_points, 3), np.float32)]

    def observe(self, scanner: Scanner, rng: np.random.Generator) -> dict[str, np.ndarray]:
        out = {}
        for i, (key, cloud) in enumerate(zip("ab", scanner.scan_visible(rng), strict=True)):
            if cloud is not None:
                self.last[i] = np.clip(cloud, -10, 10).astype(np.float32)
            out[f"cloud_{key}"] = self.last[i].copy()
            out[f"visible_{key}"] = np.int64(cloud is not None)
        return out


def _new_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    try:
        return mujoco.Renderer(model, height, width)
    except Exception as exc:  # no OpenGL context: the machine's fault, not the agent's
        raise InfrastructureError(f"the offscreen renderer cannot start ({type(exc).__name__}: {exc}); "
                                  "check MUJOCO_GL (egl, osmesa or glfw)") from exc


#: How far an object may stray beyond the table's edges, and below its top, before the episode ends [m].
WORKSPACE_MARGIN_M = 0.25


def left_workspace(scene) -> str | None:
    """``"A"`` or ``"B"`` when that object's origin is more than :data:`WORKSPACE_MARGIN_M` outside the table's
    extent or below its top (off the table, on the floor), else None."""
    from .sim.scene import TABLE_TOP_Z, TABLE_X, TABLE_Y

    m = WORKSPACE_MARGIN_M
    for name, T in (("A", scene.pose_a()), ("B", scene.pose_b())):
        x, y, z = T[:3, 3]
        if not (TABLE_X[0] - m <= x <= TABLE_X[1] + m and TABLE_Y[0] - m <= y <= TABLE_Y[1] + m and z >= TABLE_TOP_Z - m):
            return name
    return None


def _sensor(name: str, noise_scale: float):
    """The envs' depth cameras: a preset (``sim/sensor.py``; the shared default, as ``run`` and ``run_trial``)."""
    import math

    if isinstance(noise_scale, bool) or not isinstance(noise_scale, (int, float)) or not (math.isfinite(noise_scale) and noise_scale >= 0):
        raise ConfigError(f"sensor_noise_scale={noise_scale!r}: must be a finite number >= 0 (0: the ideal sensor)")
    return get_sensor(name, float(noise_scale))


class PoseAssemblyEnv(gym.Env):
    """One trial per episode; the agent acts once with its pose estimates."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(self, task: str, n_points: int = 1024, split: str = "test", render_mode: str | None = None,
                 reward: str = "sparse", sensor: str = DEFAULT_SENSOR, sensor_noise_scale: float = 1.0):
        n_points = _positive_int("n_points", n_points)
        _common_args(split, render_mode, reward)
        self.sensor = _sensor(sensor, sensor_noise_scale)
        self.task = get_task(task)
        self.split = split
        self.reward_kind = reward
        self.cam_cfg = CameraConfig(n_points=n_points, sensor=self.sensor)
        self.render_mode = render_mode
        self.observation_space = spaces.Dict({"cloud_a": _cloud_space(n_points), "cloud_b": _cloud_space(n_points),
                                              "visible_a": spaces.Discrete(2), "visible_b": spaces.Discrete(2)})
        # positions [m] within 1 m of the robot base, quaternion components: one symmetric [-1, 1] box
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(14,), dtype=np.float32)
        self._setup = None
        self._renderer: mujoco.Renderer | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        trial_seed = int(seed) if seed is not None else int(self.np_random.integers(MAX_SEED))
        self._setup = None  # a reset that fails leaves no half-built episode to step
        setup = setup_trial(self.task, trial_seed, self.split)
        scanner = Scanner(setup.scene, self.cam_cfg)
        try:
            obs = _Clouds(self.cam_cfg.n_points).observe(scanner, scan_rng(trial_seed))
        finally:
            scanner.close()
        # the refine stage's outline reads what the agent saw of A, as in a run (docs/design.md, "Estimate refinement")
        self._cloud_a = obs["cloud_a"].astype(np.float64) if obs["visible_a"] else np.zeros((0, 3))
        self._setup = setup
        return obs, {"seed": trial_seed, "shape_seed": setup.shape_seed}

    def step(self, action):
        if self._setup is None:
            raise SimAssemblyError("call reset() before step()")
        # a bad action raises here and leaves the episode as it was
        pred = action_to_prediction(validate_action(action, self.action_space, POSE_ACTION_NAMES))
        setup, self._setup = self._setup, None
        result = execute_prediction(setup, "gym", Estimate(pred, self._cloud_a, np.zeros((0, 3))))
        self._last_scene = setup.scene
        obs = {"cloud_a": np.zeros(self.observation_space["cloud_a"].shape, np.float32),
               "cloud_b": np.zeros(self.observation_space["cloud_b"].shape, np.float32),
               "visible_a": np.int64(0), "visible_b": np.int64(0)}
        info = result.to_json()
        info.pop("timings")  # wall-clock times: the rest of the result is deterministic
        # an undefined figure (e.g. outline_turn_deg where the refinement did not act) is None, as in a results file:
        # NaN is not equal to itself, so two equal results would not compare equal
        info = {k: None if isinstance(v, float) and math.isnan(v) else v for k, v in info.items()}
        if self.reward_kind == "dense":
            reward = shaped_reward(result.t_err_mm / 1000.0, math.radians(result.r_err_deg), result.success)
        else:
            reward = float(result.success)
        return obs, reward, True, False, {"result": info, "is_success": bool(result.success)}

    def render(self):
        scene = self._setup.scene if self._setup is not None else getattr(self, "_last_scene", None)
        if scene is None or self.render_mode != "rgb_array":
            return None
        if self._renderer is None or self._renderer.model is not scene.model:
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = _new_renderer(scene.model, 240, 320)
        self._renderer.update_scene(scene.data, camera="cam_left")
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class JointAssemblyEnv(gym.Env):
    """Joint-position control of the arm and gripper; sparse success reward (the suite's full check)."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(self, task: str, n_points: int = 256, control_period: float = 0.1, max_steps: int = JOINT_MAX_STEPS,
                 images: bool = False, split: str = "test", render_mode: str | None = None, reward: str = "sparse",
                 sensor: str = DEFAULT_SENSOR, sensor_noise_scale: float = 1.0, obs_mode: str = "pointcloud",
                 control_mode: str = "joint"):
        if obs_mode not in OBS_MODES:
            raise UnknownNameError("obs_mode", obs_mode, OBS_MODES)
        if control_mode not in CONTROL_MODES:
            raise UnknownNameError("control_mode", control_mode, CONTROL_MODES)
        self.obs_mode, self.control_mode = obs_mode, control_mode
        n_points = _positive_int("n_points", n_points)
        self.sensor = _sensor(sensor, sensor_noise_scale)
        self.control_period = _positive_float("control_period", control_period)
        control_dt = ExecutorConfig().control_dt
        if self.control_period < control_dt:
            raise ConfigError(f"control_period={control_period!r} [s]: must be at least one control tick "
                              f"({control_dt:g} s); it is rounded to whole ticks")
        self.max_steps = _positive_int("max_steps", max_steps)
        if not isinstance(images, bool | np.bool_):
            raise ConfigError(f"images={images!r}: must be True or False")
        _common_args(split, render_mode, reward)
        self.task = get_task(task)
        self.split = split
        self.images = bool(images)
        self.render_mode = render_mode
        self.reward_kind = reward
        # rescanned every step with the arm moving: the extrinsic refinement (sim/registration.py) registers each
        # camera on the still workcell once per trial and cannot follow the arm, so the step scans go without it
        self.cam_cfg = CameraConfig(width=160, height=120, n_points=n_points, cameras=("cam_left", "cam_right"),
                                    sensor=self.sensor, registration=None)
        lim = 2 * np.pi
        if control_mode == "joint":
            self.action_space = spaces.Box(low=np.array([-lim] * 6 + [0.0], np.float32), high=np.array([lim] * 6 + [1.0], np.float32))
            self._action_names = JOINT_ACTION_NAMES
        else:
            dp, dr = EE_DELTA_MAX
            self.action_space = spaces.Box(low=np.array([-dp] * 3 + [-dr] * 3 + [0.0], np.float32),
                                           high=np.array([dp] * 3 + [dr] * 3 + [1.0], np.float32))
            self._action_names = EE_ACTION_NAMES
            from .control.ik import IKSolver

            self._ik = IKSolver(self.task)
        obs = {
            "qpos": spaces.Box(-lim, lim, shape=(6,), dtype=np.float64),
            "qvel": spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float64),
            "gripper_gap": spaces.Box(0.0, 0.2, shape=(1,), dtype=np.float64),
        }
        n_cam, (w, h) = len(self.cam_cfg.cameras), (self.cam_cfg.width, self.cam_cfg.height)
        if obs_mode == "pointcloud":
            obs.update(cloud_a=_cloud_space(n_points), cloud_b=_cloud_space(n_points),
                       visible_a=spaces.Discrete(2), visible_b=spaces.Discrete(2))
        elif obs_mode == "state":  # the objects' true poses: for learners that are handed the state, not a scan
            obs.update(pose_a=_pose_space(), pose_b=_pose_space())
        else:  # rgbd: each camera's colour and depth with its calibration (OpenCV convention)
            obs.update(rgb=spaces.Box(0, 255, shape=(n_cam, h, w, 3), dtype=np.uint8),
                       depth=spaces.Box(0.0, np.inf, shape=(n_cam, h, w), dtype=np.float32),
                       intrinsics=spaces.Box(-np.inf, np.inf, shape=(n_cam, 3, 3), dtype=np.float64),
                       extrinsics=spaces.Box(-np.inf, np.inf, shape=(n_cam, 4, 4), dtype=np.float64))
        if self.images:
            obs["image"] = spaces.Box(0, 255, shape=(240, 320, 3), dtype=np.uint8)
        self.observation_space = spaces.Dict(obs)
        self._setup = None
        self._scanner: Scanner | None = None
        self._renderer: mujoco.Renderer | None = None
        self._rgbd_renderer: mujoco.Renderer | None = None

    def _obs(self) -> dict[str, np.ndarray]:
        s = self._setup.scene
        ids = s.robot_ids
        out = {
            "qpos": np.clip(s.data.qpos[ids.arm_qpos_adr], -2 * np.pi, 2 * np.pi).astype(np.float64),
            "qvel": s.data.qvel[ids.arm_dof_adr].astype(np.float64),
            "gripper_gap": np.clip([ids.pad_gap(s.model, s.data)], 0.0, 0.2).astype(np.float64),
        }
        if self.obs_mode == "pointcloud":
            out.update(self._clouds.observe(self._scanner, self._rng_scan))
        elif self.obs_mode == "state":
            out.update(pose_a=_pose_vector(s.pose_a()), pose_b=_pose_vector(s.pose_b()))
        else:
            out.update(self._rgbd())
        if self.images:
            out["image"] = self._render_image()
        return out

    def _zero_obs(self) -> dict[str, np.ndarray]:
        out = {k: np.zeros(v.shape, v.dtype) for k, v in self.observation_space.spaces.items() if isinstance(v, spaces.Box)}
        out.update({k: np.int64(0) for k, v in self.observation_space.spaces.items() if isinstance(v, spaces.Discrete)})
        for k in ("pose_a", "pose_b"):  # a valid pose: the identity quaternion
            if k in out:
                out[k][3] = 1.0
        return out

    def _ee_target(self, dp: np.ndarray, drot: np.ndarray) -> np.ndarray | None:
        """Arm joint targets [rad] that move the TCP by ``dp`` [m] (world frame) and turn it by the rotation vector
        ``drot`` [rad] (world axes, about the TCP), solved by mink from the arm's joints now; None when IK fails."""
        from .geometry import axis_angle_to_matrix

        s = self._setup.scene
        tcp = s.robot_ids.tcp_site
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = s.data.site_xmat[tcp].reshape(3, 3), s.data.site_xpos[tcp]
        angle = float(np.linalg.norm(drot))
        R = axis_angle_to_matrix(drot / angle, angle) if angle > 1e-12 else np.eye(3)
        target = np.eye(4)
        target[:3, :3], target[:3, 3] = R @ T[:3, :3], T[:3, 3] + dp
        return self._ik.solve(target, s.data.qpos[s.robot_ids.arm_qpos_adr].copy())

    def _rgbd(self) -> dict[str, np.ndarray]:
        """Every camera of the scan's config: colour (uint8), the sensor's depth [m] (0: no return), ``K`` [px] and
        ``T_world_cam`` [m], both OpenCV's convention (``sim/perception.py``)."""
        s, cfg = self._setup.scene, self.cam_cfg
        w, h = cfg.width, cfg.height
        if self._rgbd_renderer is None or self._rgbd_renderer.model is not s.model:
            if self._rgbd_renderer is not None:
                self._rgbd_renderer.close()
            self._rgbd_renderer = _new_renderer(s.model, h, w)
        depth_renderer = shared_renderer(s.model, h, w)
        rgb, depth, K, T = [], [], [], []
        for cam in self._scanner.cam_ids:
            d, seg = depth_renderer.render(s.data, cam)
            f, _, _ = camera_intrinsics(s.model, cam, w, h)
            pos, mat = s.data.cam_xpos[cam].copy(), s.data.cam_xmat[cam].reshape(3, 3).copy()
            measured, _, _, _ = sense(self.sensor, d.astype(np.float64), [], f, pos, mat, self._rng_scan)
            depth.append(np.where(np.isfinite(measured) & (measured > 0), measured, 0.0).astype(np.float32))
            self._rgbd_renderer.update_scene(s.data, camera=int(cam))
            rgb.append(self._rgbd_renderer.render().copy())
            K.append(camera_matrix_cv(s.model, cam, w, h))
            T.append(camera_pose_cv(s.data, cam))
        return {"rgb": np.stack(rgb), "depth": np.stack(depth), "intrinsics": np.stack(K), "extrinsics": np.stack(T)}

    def _render_image(self) -> np.ndarray:
        s = self._setup.scene
        if self._renderer is None or self._renderer.model is not s.model:
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = _new_renderer(s.model, 240, 320)
        self._renderer.update_scene(s.data, camera="cam_left")
        return self._renderer.render().copy()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        trial_seed = int(seed) if seed is not None else int(self.np_random.integers(MAX_SEED))
        if self._scanner is not None:
            self._scanner.close()
            self._scanner = None
        self._setup = None  # a reset that fails leaves no half-built episode to step
        self._setup = setup_trial(self.task, trial_seed, self.split)
        self._scanner = Scanner(self._setup.scene, self.cam_cfg)
        self._rng_scan = scan_rng(trial_seed)
        self._clouds = _Clouds(self.cam_cfg.n_points)
        self._executor = Executor(self._setup.scene)
        # released = pads wider than any way of holding A (docs/design.md, "Success checks")
        self._grasp_width = max(g.width for g in self._setup.pair.grasps)
        self._ok_since: float | None = None  # sim time [s] since which the full check has passed
        self._steps = 0
        self._ended: str | None = None  # "terminated" or "truncated" once the episode is over
        return self._obs(), {"seed": trial_seed, "shape_seed": self._setup.shape_seed}

    def step(self, action):
        if self._setup is None:
            raise SimAssemblyError("call reset() before step()")
        if self._ended is not None:  # nothing simulates past an episode's end: its last step was its outcome
            raise SimAssemblyError(f"the episode is over ({self._ended} at step {self._steps}): call reset() before step()")
        out = self._step(action)
        if out[2] or out[3]:
            self._ended = "terminated" if out[2] else "truncated"
        if self.control_mode == "ee_delta":
            out[4]["ik_failed"] = self._last_ik_failed
        return out

    def _step(self, action):
        # validated before anything moves: a bad action raises and the step is not counted
        a = validate_action(action, self.action_space, self._action_names)
        ik_failed = False
        if self.control_mode == "ee_delta":
            q_target = self._ee_target(a[:3], a[3:6])
            ik_failed = q_target is None
            if ik_failed:  # out of reach, or the gripper would meet the table: the arm holds where it is
                q_target = self._setup.scene.data.qpos[self._setup.scene.robot_ids.arm_qpos_adr].copy()
            a = np.concatenate([q_target, a[6:]])
        self._last_ik_failed = ik_failed
        g = robot.GRIPPER_OPEN + float(a[6]) * (robot.GRIPPER_CLOSED - robot.GRIPPER_OPEN)
        n = max(1, int(round(self.control_period / self._executor.control_dt)))
        unstable = None
        for _ in range(n):
            unstable = self._executor.step(a[:6], g)
            if unstable:
                break
        self._steps += 1
        s = self._setup.scene
        if unstable:
            info = {"unstable": unstable, "failure": "unstable", "is_success": False,
                    "t_err_mm": float("nan"), "r_err_deg": float("nan")}
            return self._zero_obs(), (-1.0 if self.reward_kind == "dense" else 0.0), True, False, info
        gone = left_workspace(s)
        if gone is not None:  # knocked off the table or flung away: nothing a policy does can assemble it now
            info = {"unstable": None, "failure": "left_workspace", "left_workspace": gone, "is_success": False,
                    "check_passing": False, "t_err_mm": float("nan"), "r_err_deg": float("nan")}
            return self._obs(), (-1.0 if self.reward_kind == "dense" else 0.0), True, False, info
        chk = check_trial(s, self._grasp_width)
        now = float(s.data.time)
        if chk.success:
            self._ok_since = now if self._ok_since is None else self._ok_since
        else:
            self._ok_since = None
        # settled: the full check has held for the task's settle time, as a trial's check follows its settle
        success = self._ok_since is not None and now - self._ok_since >= self.task.success.settle_time - 1e-9
        truncated = (not success) and self._steps >= self.max_steps
        info = {"unstable": None, "failure": None if success else (chk.failure or "not_settled"),
                "is_success": success, "check_passing": bool(chk.success),
                "t_err_mm": chk.t_err * 1000, "r_err_deg": float(np.degrees(chk.r_err))}
        reward = shaped_reward(chk.t_err, chk.r_err, success) if self.reward_kind == "dense" else float(success)
        return self._obs(), reward, success, truncated, info

    def render(self):
        if self._setup is None or self.render_mode != "rgb_array":
            return None
        return self._render_image()

    def close(self):
        for r in (self._scanner, self._renderer, self._rgbd_renderer):
            if r is not None:
                r.close()
        self._scanner = self._renderer = self._rgbd_renderer = None


def env_ids() -> list[str]:
    return [f"simassembly/{n.capitalize()}{kind}-v0" for n in task_names() for kind in ("", "Joint")]


def register_all() -> None:
    """Register both envs of every task. A tasks folder that cannot be listed (``SIMASSEMBLY_TASKS_DIR`` missing or
    empty) registers none and warns with the reason, so that importing the module never fails."""
    try:
        names = task_names()
    except ConfigError as exc:
        warnings.warn(f"simassembly.envs: no environment registered: {exc}", stacklevel=2)
        return
    for name in names:
        cap = name.capitalize()
        if f"simassembly/{cap}-v0" not in gym.registry:
            # no time limit: the episode terminates itself after its one step, and a TimeLimit of 1 would also
            # truncate it (terminated and truncated are never both true)
            gym.register(id=f"simassembly/{cap}-v0", entry_point=PoseAssemblyEnv, kwargs={"task": name})
        if f"simassembly/{cap}Joint-v0" not in gym.registry:
            gym.register(id=f"simassembly/{cap}Joint-v0", entry_point=JointAssemblyEnv, kwargs={"task": name},
                         max_episode_steps=JOINT_MAX_STEPS)


register_all()
