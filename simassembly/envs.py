"""gymnasium environments over the trial pipeline, registered per task on import.

    import gymnasium as gym, simassembly.envs
    env = gym.make("simassembly/Bread-v0")        # pose level
    env = gym.make("simassembly/BreadJoint-v0")   # joint level

Pose level (``<Task>-v0``): one step per trial. ``reset(seed=s)`` builds trial
``s`` (as ``python -m simassembly.run`` would) and returns the camera clouds
``{"cloud_a", "cloud_b"}`` (N,3) [m]. The action is the predicted pose of each
object as ``[p_a (3) [m], q_a (4, wxyz), p_b (3) [m], q_b (4, wxyz)]``, all in [-1, 1]: the estimated
body pose ``T_world_X = inv(M_X)`` (quaternions are normalised; a zero
quaternion means identity). The step plans, executes and checks; reward 1.0 on
success, else 0.0; the episode ends; ``info`` holds the trial's result.

Joint level (``<Task>Joint-v0``): action ``[q_target (6) [rad], gripper (1) in
[0, 1] = open..closed]`` held for ``control_period`` [s]; observation
``{"qpos", "qvel", "gripper_gap", "cloud_a", "cloud_b"}`` (clouds rescanned at
each step, smaller renders), plus ``image`` (H,W,3) uint8 from ``cam_left``
with ``images=True``. Reward 1.0 and termination once A sits assembled in B
(pose tolerance and task predicate, :func:`simassembly.eval.checks.check_assembly`);
truncated after ``max_steps``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from .control.executor import Executor
from .errors import SimAssemblyError
from .eval.checks import check_assembly
from .eval.trial import execute_prediction, setup_trial
from .geometry import make_pose, quat_wxyz_to_matrix
from .policies.base import PosePrediction
from .seeding import scan_rng
from .sim import robot
from .sim.perception import CameraConfig, Scanner
from .tasks import get_task, task_names

MAX_SEED = 2**31 - 1


def _cloud_space(n: int) -> spaces.Box:
    return spaces.Box(low=-10.0, high=10.0, shape=(n, 3), dtype=np.float32)


def action_to_prediction(action: np.ndarray) -> PosePrediction:
    """Flat pose action -> PosePrediction (``M_X = inv(T_world_X)``)."""
    a = np.asarray(action, dtype=np.float64).reshape(14)
    poses = []
    for off in (0, 7):
        q = a[off + 3: off + 7]
        n = np.linalg.norm(q)
        R = quat_wxyz_to_matrix(q / n) if n > 1e-9 else np.eye(3)
        poses.append(make_pose(R, a[off: off + 3]))
    inv = [np.linalg.inv(T) for T in poses]
    return PosePrediction(m_a=inv[0], m_b=inv[1])


class PoseAssemblyEnv(gym.Env):
    """One trial per episode; the agent acts once with its pose estimates."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: str, n_points: int = 1024, split: str = "test", render_mode: str | None = None):
        self.task = get_task(task)
        self.split = split
        self.cam_cfg = CameraConfig(n_points=n_points)
        self.render_mode = render_mode
        self.observation_space = spaces.Dict({"cloud_a": _cloud_space(n_points), "cloud_b": _cloud_space(n_points)})
        # positions [m] within 1 m of the robot base, quaternion components: one symmetric [-1, 1] box
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(14,), dtype=np.float32)
        self._setup = None
        self._renderer: mujoco.Renderer | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        trial_seed = int(seed) if seed is not None else int(self.np_random.integers(MAX_SEED))
        self._setup = setup_trial(self.task, trial_seed, self.split)
        scanner = Scanner(self._setup.scene, self.cam_cfg)
        try:
            ca, cb = scanner.scan(scan_rng(trial_seed))
        finally:
            scanner.close()
        obs = {"cloud_a": ca.astype(np.float32), "cloud_b": cb.astype(np.float32)}
        return obs, {"seed": trial_seed, "shape_seed": self._setup.shape_seed}

    def step(self, action):
        if self._setup is None:
            raise SimAssemblyError("call reset() before step()")
        setup, self._setup = self._setup, None
        result = execute_prediction(setup, "gym", action_to_prediction(action))
        self._last_scene = setup.scene
        obs = {k: np.zeros(v.shape, np.float32) for k, v in self.observation_space.spaces.items()}
        info = result.to_json()
        info.pop("timings")  # wall-clock times: the rest of the result is deterministic
        return obs, float(result.success), True, False, {"result": info}

    def render(self):
        scene = self._setup.scene if self._setup is not None else getattr(self, "_last_scene", None)
        if scene is None or self.render_mode != "rgb_array":
            return None
        if self._renderer is None or self._renderer.model is not scene.model:
            self._renderer = mujoco.Renderer(scene.model, 240, 320)
        self._renderer.update_scene(scene.data, camera="cam_left")
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class JointAssemblyEnv(gym.Env):
    """Joint-position control of the arm and gripper; sparse success reward."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: str, n_points: int = 256, control_period: float = 0.1, max_steps: int = 300,
                 images: bool = False, split: str = "test", render_mode: str | None = None):
        self.task = get_task(task)
        self.split = split
        self.control_period = float(control_period)
        self.max_steps = int(max_steps)
        self.images = images
        self.render_mode = render_mode
        self.cam_cfg = CameraConfig(width=160, height=120, n_points=n_points, cameras=("cam_left", "cam_right"))
        lim = 2 * np.pi
        self.action_space = spaces.Box(low=np.array([-lim] * 6 + [0.0], np.float32), high=np.array([lim] * 6 + [1.0], np.float32))
        obs = {
            "qpos": spaces.Box(-lim, lim, shape=(6,), dtype=np.float64),
            "qvel": spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float64),
            "gripper_gap": spaces.Box(0.0, 0.2, shape=(1,), dtype=np.float64),
            "cloud_a": _cloud_space(n_points), "cloud_b": _cloud_space(n_points),
        }
        if images:
            obs["image"] = spaces.Box(0, 255, shape=(240, 320, 3), dtype=np.uint8)
        self.observation_space = spaces.Dict(obs)
        self._setup = None
        self._scanner: Scanner | None = None
        self._renderer: mujoco.Renderer | None = None

    def _obs(self) -> dict[str, np.ndarray]:
        s = self._setup.scene
        ids = s.robot_ids
        ca, cb = self._scanner.scan(self._rng_scan)
        out = {
            "qpos": np.clip(s.data.qpos[ids.arm_qpos_adr], -2 * np.pi, 2 * np.pi).astype(np.float64),
            "qvel": s.data.qvel[ids.arm_dof_adr].astype(np.float64),
            "gripper_gap": np.clip([ids.pad_gap(s.model, s.data)], 0.0, 0.2).astype(np.float64),
            "cloud_a": np.clip(ca, -10, 10).astype(np.float32), "cloud_b": np.clip(cb, -10, 10).astype(np.float32),
        }
        if self.images:
            out["image"] = self._render_image()
        return out

    def _render_image(self) -> np.ndarray:
        s = self._setup.scene
        if self._renderer is None or self._renderer.model is not s.model:
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = mujoco.Renderer(s.model, 240, 320)
        self._renderer.update_scene(s.data, camera="cam_left")
        return self._renderer.render().copy()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        trial_seed = int(seed) if seed is not None else int(self.np_random.integers(MAX_SEED))
        if self._scanner is not None:
            self._scanner.close()
        self._setup = setup_trial(self.task, trial_seed, self.split)
        self._scanner = Scanner(self._setup.scene, self.cam_cfg)
        self._rng_scan = scan_rng(trial_seed)
        self._executor = Executor(self._setup.scene)
        self._steps = 0
        return self._obs(), {"seed": trial_seed, "shape_seed": self._setup.shape_seed}

    def step(self, action):
        if self._setup is None:
            raise SimAssemblyError("call reset() before step()")
        a = np.clip(np.asarray(action, dtype=np.float64), self.action_space.low, self.action_space.high)
        g = robot.GRIPPER_OPEN + float(a[6]) * (robot.GRIPPER_CLOSED - robot.GRIPPER_OPEN)
        n = max(1, int(round(self.control_period / self._executor.control_dt)))
        unstable = None
        for _ in range(n):
            unstable = self._executor.step(a[:6], g)
            if unstable:
                break
        self._steps += 1
        s = self._setup.scene
        chk = check_assembly(s.pose_a(), s.pose_b(), s.pair, self.task)
        terminated = bool(chk.success) or unstable is not None
        truncated = (not terminated) and self._steps >= self.max_steps
        info = {"unstable": unstable, "t_err_mm": chk.t_err * 1000, "r_err_deg": float(np.degrees(chk.r_err))}
        if unstable:
            obs = {k: np.zeros(v.shape, v.dtype) for k, v in self.observation_space.spaces.items()}
            return obs, 0.0, True, False, info
        return self._obs(), float(chk.success), terminated, truncated, info

    def render(self):
        if self._setup is None or self.render_mode != "rgb_array":
            return None
        return self._render_image()

    def close(self):
        for r in (self._scanner, self._renderer):
            if r is not None:
                r.close()
        self._scanner = self._renderer = None


def env_ids() -> list[str]:
    return [f"simassembly/{n.capitalize()}{kind}-v0" for n in task_names() for kind in ("", "Joint")]


def register_all() -> None:
    for name in task_names():
        cap = name.capitalize()
        if f"simassembly/{cap}-v0" not in gym.registry:
            gym.register(id=f"simassembly/{cap}-v0", entry_point=PoseAssemblyEnv, kwargs={"task": name})
        if f"simassembly/{cap}Joint-v0" not in gym.registry:
            gym.register(id=f"simassembly/{cap}Joint-v0", entry_point=JointAssemblyEnv, kwargs={"task": name})


register_all()
