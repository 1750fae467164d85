"""KambaraVectorEnv: N vehicles behind Gymnasium's ``VectorEnv`` API (NEXT_STEP autoreset).

``gym.make_vec("Kambara-DepthHeading-v0", num_envs=N)`` builds it through the registered
``vector_entry_point``. Vehicle i is a :class:`~kambara_env.env.KambaraEnv` seeded with
``seed + i`` (as ``SyncVectorEnv`` does), so its trajectory equals the single env's with
that seed; observations, rewards and flags are returned as arrays and the per-vehicle
info as Gymnasium's vector info dict (``info[key]`` arrays with ``info["_" + key]``
masks).

Stepping is a loop over the vehicles in one process: each vehicle's dynamics, sensor
suite and filter run in their compiled kernels, but the loop itself is Python, so the
cost per env-step is the single env's minus the wrapper overhead. SB3 takes its own
``VecEnv`` (use ``stable_baselines3.common.env_util.make_vec_env`` on the single env).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from kambara_env.env import KambaraEnv


class KambaraVectorEnv(VectorEnv):
    """``num_envs`` Kambara vehicles; kwargs as :class:`KambaraEnv` plus
    ``max_episode_steps`` (truncation, applied per vehicle)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"],
                "render_fps": KambaraEnv.metadata["render_fps"]}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None,
                 render_mode: str | None = None, **kwargs: Any):
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs = {num_envs!r}; expected an integer >= 1")
        if max_episode_steps is not None and not (isinstance(max_episode_steps, int)
                                                  and max_episode_steps >= 1):
            raise ValueError(f"max_episode_steps = {max_episode_steps!r}; expected an "
                             "integer >= 1 or None")
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        self.envs = [KambaraEnv(render_mode=render_mode, **kwargs) for _ in range(num_envs)]
        first = self.envs[0]
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, num_envs)
        self.action_space = batch_space(first.action_space, num_envs)
        self._obs = np.zeros((num_envs,) + first.observation_space.shape, np.float32)
        self._elapsed = np.zeros(num_envs, np.int64)
        self._autoreset = np.zeros(num_envs, np.bool_)

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict | None = None):
        if seed is None or isinstance(seed, int):
            seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset got {len(seeds)} seeds for {self.num_envs} envs")
        infos: dict[str, Any] = {}
        for i, (env, s) in enumerate(zip(self.envs, seeds, strict=True)):
            self._obs[i], info = env.reset(seed=s, options=options)
            infos = self._add_info(infos, info, i)
        self._elapsed[:] = 0
        self._autoreset[:] = False
        return self._obs.copy(), infos

    def step(self, actions):
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions have shape {actions.shape}, expected "
                             f"{self.action_space.shape}")
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, np.bool_)
        truncated = np.zeros(self.num_envs, np.bool_)
        infos: dict[str, Any] = {}
        for i, env in enumerate(self.envs):
            if self._autoreset[i]:
                # NEXT_STEP: the step after an episode ends resets and ignores the action.
                self._obs[i], info = env.reset()
                self._elapsed[i] = 0
            else:
                self._obs[i], rewards[i], terminated[i], _, info = env.step(actions[i])
                self._elapsed[i] += 1
                truncated[i] = (self.max_episode_steps is not None
                                and self._elapsed[i] >= self.max_episode_steps
                                and not terminated[i])
            infos = self._add_info(infos, info, i)
        self._autoreset = terminated | truncated
        return self._obs.copy(), rewards, terminated, truncated, infos

    def render(self):
        if self.render_mode is None:
            return None
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()
