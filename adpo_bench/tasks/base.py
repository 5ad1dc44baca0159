"""What every task's environment looks like to the harness.

A task's ``make_env(n_envs, seed, normalization)`` returns a :class:`ChunkedVectorEnv`: a
Gymnasium vector env whose actions are chunks ``(n_envs, act_steps, act_dim)`` in [-1, 1],
whose observations are normalised to [-1, 1], and which resets finished envs in the same step
(Gymnasium's ``AutoresetMode.SAME_STEP``). Its ``info`` always carries:

* ``final_obs``: ``(n_envs, obs_dim)``; the last observation of envs whose episode ended in this
  step, and the current observation elsewhere;
* ``success``: ``(n_envs,)`` bool; whether the episode that ended in this step succeeded (False
  where the task has no success notion or no episode ended);
* ``env_steps``: ``(n_envs,)`` int; env steps executed in this chunk (fewer than ``act_steps``
  where an episode ended inside it).

``step_async``/``step_wait`` let the harness overlap env stepping with policy sampling.
``get_state``/``set_state`` (optional) capture everything that determines the envs' future
(simulator state, step counters, RNG) as numpy arrays and plain Python values, so that a cell
resumed from a checkpoint continues its episodes exactly; envs without them are reset on resume.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float32]

# The DPPO reference's robomimic network and pre-training optimiser (lr 1e-4 cosine to 1e-5, batch 256),
# which the manipulation tasks beyond the study use too; each task adds its number of updates.
RESIDUAL_512_PRETRAIN: dict[str, Any] = {
    "mlp_dims": (512, 512, 512),
    "time_dim": 16,
    "activation": "mish",
    "lr": 1e-4,
    "min_lr": 1e-5,
    "batch_size": 256,
}


@dataclass(frozen=True)
class Normalization:
    """Min/max bounds mapping raw observations and actions to [-1, 1] (the reference's scheme)."""

    obs_min: NDArray[np.float64]
    obs_max: NDArray[np.float64]
    act_min: NDArray[np.float64]
    act_max: NDArray[np.float64]

    KEYS = ("obs_min", "obs_max", "act_min", "act_max")

    @staticmethod
    def identity(obs_dim: int, act_dim: int) -> Normalization:
        """Bounds of [-1, 1]: for tasks whose env is normalised by construction."""
        return Normalization(-np.ones(obs_dim), np.ones(obs_dim), -np.ones(act_dim), np.ones(act_dim))

    @staticmethod
    def from_data(observations: NDArray[Any], actions: NDArray[Any]) -> Normalization:
        return Normalization(
            obs_min=observations.min(axis=0).astype(np.float64),
            obs_max=observations.max(axis=0).astype(np.float64),
            act_min=actions.min(axis=0).astype(np.float64),
            act_max=actions.max(axis=0).astype(np.float64),
        )

    def normalize_obs(self, obs: NDArray[Any]) -> FloatArray:
        scaled = 2.0 * ((obs - self.obs_min) / (self.obs_max - self.obs_min + 1e-6) - 0.5)
        return scaled.astype(np.float32)

    def unnormalize_obs(self, obs: NDArray[Any]) -> NDArray[np.float64]:
        return (obs / 2.0 + 0.5) * (self.obs_max - self.obs_min + 1e-6) + self.obs_min

    def normalize_action(self, action: NDArray[Any]) -> FloatArray:
        scaled = 2.0 * ((action - self.act_min) / (self.act_max - self.act_min + 1e-6) - 0.5)
        return scaled.astype(np.float32)

    def unnormalize_action(self, action: NDArray[Any]) -> NDArray[np.float64]:
        return (action / 2.0 + 0.5) * (self.act_max - self.act_min + 1e-6) + self.act_min

    def to_arrays(self) -> dict[str, NDArray[np.float64]]:
        return {
            "obs_min": self.obs_min,
            "obs_max": self.obs_max,
            "act_min": self.act_min,
            "act_max": self.act_max,
        }

    @staticmethod
    def from_arrays(arrays: dict[str, Any]) -> Normalization:
        return Normalization(**{k: np.asarray(arrays[k], dtype=np.float64) for k in Normalization.KEYS})


class ChunkedVectorEnv(gym.vector.VectorEnv):  # type: ignore[misc]
    """Base for the harness's vector envs; adds the asynchronous step pair."""

    num_envs: int
    obs_dim: int
    act_dim: int
    act_steps: int

    _pending_actions: NDArray[Any] | None = None

    def get_state(self) -> dict[str, Any]:
        raise NotImplementedError(f"{type(self).__name__} cannot save its state")

    def set_state(self, state: dict[str, Any]) -> None:
        raise NotImplementedError(f"{type(self).__name__} cannot restore a state")

    def step_async(self, actions: NDArray[Any]) -> None:
        self._pending_actions = actions

    def step_wait(self) -> tuple[FloatArray, NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict]:
        if self._pending_actions is None:
            raise RuntimeError("step_wait called without step_async")
        actions, self._pending_actions = self._pending_actions, None
        return self.step(actions)  # type: ignore[no-any-return]
