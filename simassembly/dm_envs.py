"""The joint-level environment as a ``dm_env.Environment``, for learners on DeepMind's stack (Acme and the like).

    from simassembly.dm_envs import AssemblyDmEnv
    env = AssemblyDmEnv("bread", seed=0, obs_mode="state", control_mode="ee_delta")
    ts = env.reset()            # dm_env.TimeStep, StepType.FIRST
    ts = env.step(action)       # MID, then LAST on success, failure or the step limit

It is :class:`simassembly.envs.JointAssemblyEnv` (every keyword of it: ``obs_mode``, ``control_mode``, ``sensor``,
``max_steps``, ...) under dm_env's protocol: specs from its spaces, ``termination`` (discount 0) when the episode
terminates, ``truncation`` (discount 1) at the step limit, and a ``step`` after ``LAST`` (or on a fresh
environment) starting the next episode, as dm_env defines. Episode ``k`` is trial ``seed + k``.

The physics is the trial's own ``MjModel``/``MjData`` stepped by the suite's executor, scanned by its cameras and
checked by its success check, so the dm_env and the gymnasium environments are one environment. dm_control's
``control.Environment`` would need its own ``Physics`` and task loop around that state; ``dm_env`` (which
dm-control brings) is the interface it serves, and this module speaks it directly.
"""

from __future__ import annotations

from typing import Any

import dm_env
import numpy as np
from dm_env import specs
from gymnasium import spaces

from .envs import JointAssemblyEnv
from .errors import ConfigError


def spec_of(space: spaces.Space, name: str) -> Any:
    """The dm_env spec of a gymnasium space: a Box as a ``BoundedArray`` (an ``Array`` where it is unbounded), a
    Discrete as a ``DiscreteArray`` of int64, a Dict as a dict of specs."""
    if isinstance(space, spaces.Dict):
        return {k: spec_of(v, k) for k, v in space.spaces.items()}
    if isinstance(space, spaces.Discrete):
        return specs.DiscreteArray(int(space.n), dtype=np.int64, name=name)
    if isinstance(space, spaces.Box):
        if np.isinf(space.low).any() or np.isinf(space.high).any():
            return specs.Array(space.shape, space.dtype, name=name)
        return specs.BoundedArray(space.shape, space.dtype, space.low, space.high, name=name)
    raise ConfigError(f"{name}: a {type(space).__name__} space has no dm_env spec here")


class AssemblyDmEnv(dm_env.Environment):
    """``task``'s joint-level environment under dm_env's protocol; ``seed``: the first episode's trial seed (>= 0)."""

    def __init__(self, task: str, seed: int = 0, **kwargs):
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ConfigError(f"seed={seed!r}: must be an integer >= 0")
        self._env = JointAssemblyEnv(task, **kwargs)
        self._next_seed = int(seed)
        self._needs_reset = True
        self._obs_spec = spec_of(self._env.observation_space, "observation")
        self._action_spec = spec_of(self._env.action_space, "action")

    def reset(self) -> dm_env.TimeStep:
        obs, _ = self._env.reset(seed=self._next_seed)
        self._next_seed += 1
        self._needs_reset = False
        return dm_env.restart(obs)

    def step(self, action) -> dm_env.TimeStep:
        if self._needs_reset:  # dm_env: a step on a fresh environment, or after LAST, starts an episode
            return self.reset()
        obs, reward, terminated, truncated, _ = self._env.step(action)
        if terminated or truncated:
            self._needs_reset = True
            return dm_env.termination(float(reward), obs) if terminated else dm_env.truncation(float(reward), obs)
        return dm_env.transition(float(reward), obs)

    def observation_spec(self):
        return self._obs_spec

    def action_spec(self):
        return self._action_spec

    def close(self) -> None:
        self._env.close()
