"""Chunked single envs vectorised with Gymnasium's ``SyncVectorEnv`` / ``AsyncVectorEnv``.

A task that has one Gymnasium env per episode stream wraps it so that its ``step`` executes a
whole action chunk and reports ``info["env_steps"]`` (and ``info["success"]`` when an episode
ends with the task's success notion), and exposes its full simulator state as a
``simulator_state`` property. :class:`GymChunkedVectorEnv` turns ``n`` such envs into the
:class:`~adpo_bench.tasks.base.ChunkedVectorEnv` the harness expects, autoresetting in the same
step (``AutoresetMode.SAME_STEP``), with the ended episodes' last observations in ``final_obs``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv
from numpy.typing import NDArray

from adpo_bench.tasks.base import ChunkedVectorEnv, FloatArray, Normalization

Vectorization = Literal["sync", "async"]


def box(space: gym.Space) -> gym.spaces.Box:
    if not isinstance(space, gym.spaces.Box):
        raise TypeError(f"expected a Box space, got {space}")
    return space


class GymChunkedVectorEnv(ChunkedVectorEnv):
    """``len(factories)`` chunked envs stepped together; env ``i`` is seeded ``seed + i`` at the first reset."""

    def __init__(
        self,
        factories: Sequence[Callable[[], gym.Env]],
        seed: int | None,
        normalization: Normalization,
        *,
        act_steps: int,
        max_episode_steps: int,
        vectorization: Vectorization = "sync",
    ):
        vector_cls = {"sync": SyncVectorEnv, "async": AsyncVectorEnv}[vectorization]
        self._vec = vector_cls(list(factories), autoreset_mode=AutoresetMode.SAME_STEP)
        self.normalization = normalization
        self.num_envs = len(factories)
        self.act_steps = act_steps
        self.max_episode_steps = max_episode_steps
        self.single_observation_space = self._vec.single_observation_space
        self.single_action_space = self._vec.single_action_space
        self.observation_space = self._vec.observation_space
        self.action_space = self._vec.action_space
        self.obs_dim = box(self.single_observation_space).shape[0]
        self.act_dim = box(self.single_action_space).shape[1]
        self.metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}
        self._seed = seed
        self._seeded = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[FloatArray, dict]:
        if seed is None and not self._seeded:
            seed = self._seed
        self._seeded = True
        obs, _ = self._vec.reset(seed=seed, options=options)
        return obs, {}

    def step(
        self, actions: NDArray[Any]
    ) -> tuple[FloatArray, NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict]:
        obs, reward, terminated, truncated, info = self._vec.step(np.asarray(actions, dtype=np.float32))
        final_obs = obs.copy()
        env_steps = self._info_array(info, "env_steps", np.int64)
        success = np.zeros(self.num_envs, dtype=bool)
        if "_final_obs" in info:
            ended = info["_final_obs"]
            final_obs[ended] = np.stack(info["final_obs"][ended])
            final_info = info["final_info"]
            env_steps = env_steps + self._info_array(final_info, "env_steps", np.int64)
            success = self._info_array(final_info, "success", np.bool_) & ended
        return (
            obs,
            np.asarray(reward, dtype=np.float64),
            np.asarray(terminated, dtype=bool),
            np.asarray(truncated, dtype=bool),
            {"final_obs": final_obs, "success": success, "env_steps": env_steps},
        )

    def get_state(self) -> dict[str, Any]:
        return {"envs": list(self._vec.get_attr("simulator_state"))}

    def set_state(self, state: dict[str, Any]) -> None:
        self._vec.set_attr("simulator_state", list(state["envs"]))

    def _info_array(self, info: dict[str, Any], key: str, dtype: type) -> NDArray[Any]:
        values = info.get(key)
        if values is None:
            return np.zeros(self.num_envs, dtype=dtype)
        return np.asarray(values, dtype=dtype)

    def close(self, **kwargs: Any) -> None:
        self._vec.close(**kwargs)
