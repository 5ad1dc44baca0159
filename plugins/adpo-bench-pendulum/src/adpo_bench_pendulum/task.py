"""The ``pendulum`` task: Gymnasium's Pendulum-v1 as an adpo_bench task, chunked and normalised.

Swing a pendulum up from a random angle and keep it upright: observation (cos θ, sin θ, θ̇), action
one torque in [-2, 2], reward −(θ² + 0.1·θ̇² + 0.001·u²) per env step, 200 steps per episode (no
termination). The harness sees observations and actions normalised to [-1, 1] with the bounds of the
demonstrations, and executes a chunk of 4 actions per step (reward summed over the chunk).

Scores are normalised between the mean return of a uniform-random policy (0) and that of the
swing-up controller this plugin's demonstrator follows at full strength (1): both constants are
recomputed by ``tests/test_pendulum.py``.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from adpo_bench.specs import TaskSpec
from adpo_bench.tasks.base import FloatArray, Normalization
from adpo_bench.tasks.vector import GymChunkedVectorEnv, box

ENV_ID = "Pendulum-v1"
OBS_DIM, ACT_DIM = 3, 1
ACT_STEPS = 4
EPISODE_STEPS = 200
# mean returns over 1000 episodes from seed 0 (tests/test_pendulum.py recomputes them)
RANDOM_RETURN = -1224.2
EXPERT_RETURN = -146.9
DATASET_ID = "adpo_bench_pendulum/pendulum/medium-v0"


class ChunkedPendulum(gym.Wrapper):  # type: ignore[misc]
    """One Pendulum-v1 through the demonstrations' normalisation, stepped one action chunk at a time."""

    def __init__(self, normalization: Normalization, act_steps: int = ACT_STEPS) -> None:
        super().__init__(gym.make(ENV_ID, max_episode_steps=EPISODE_STEPS))
        self.normalization = normalization
        torque = box(self.env.action_space)
        self._low, self._high = torque.low.astype(np.float64), torque.high.astype(np.float64)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (act_steps, ACT_DIM), np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[FloatArray, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        return self.normalization.normalize_obs(obs), info

    def step(self, chunk: NDArray[Any]) -> tuple[FloatArray, float, bool, bool, dict]:
        raw = self.normalization.unnormalize_action(np.clip(np.asarray(chunk, dtype=np.float64), -1.0, 1.0))
        total, executed = 0.0, 0
        terminated = truncated = False
        for action in np.clip(raw, self._low, self._high):
            obs, reward, terminated, truncated, _ = self.env.step(action.astype(np.float32))
            total += float(reward)
            executed += 1
            if terminated or truncated:
                break
        return self.normalization.normalize_obs(obs), total, bool(terminated), bool(truncated), {"env_steps": executed}

    @property
    def simulator_state(self) -> dict[str, Any]:
        """Everything the episode's future depends on: (θ, θ̇), the time-limit count and the reset RNG."""
        base: Any = self.env.unwrapped
        return {
            "state": np.asarray(base.state, dtype=np.float64).copy(),
            "elapsed_steps": int(self.env.get_wrapper_attr("_elapsed_steps")),
            "rng": base.np_random.bit_generator.state,
        }

    @simulator_state.setter
    def simulator_state(self, state: dict[str, Any]) -> None:
        base: Any = self.env.unwrapped
        base.state = np.asarray(state["state"], dtype=np.float64).copy()
        self.env.set_wrapper_attr("_elapsed_steps", int(state["elapsed_steps"]))
        base.np_random.bit_generator.state = state["rng"]


def make_env(n_envs: int, seed: int | None = None, normalization: Normalization | None = None) -> GymChunkedVectorEnv:
    if normalization is None:
        raise ValueError(
            "pendulum needs the demonstrations' normalization (saved with its checkpoint) to build its env"
        )
    return GymChunkedVectorEnv(
        [partial(ChunkedPendulum, normalization)] * n_envs,
        seed,
        normalization,
        act_steps=ACT_STEPS,
        max_episode_steps=EPISODE_STEPS,
    )


PENDULUM = TaskSpec(
    name="pendulum",
    version=1,
    family="gym-classic",
    obs_dim=OBS_DIM,
    act_dim=ACT_DIM,
    act_steps=ACT_STEPS,
    max_episode_steps=EPISODE_STEPS,
    make_env=make_env,
    gamma=0.99,
    score_min=RANDOM_RETURN,
    score_max=EXPERT_RETURN,
    has_success=False,
    default_checkpoint="pendulum-medium-bc",
    dataset=DATASET_ID,
    pretrain={"mlp_dims": (128, 128, 128), "n_updates": 8_000, "ema_start": 500},
    description="Gymnasium Pendulum-v1 swing-up (obs 3, act 1), chunks of 4; medium scripted demonstrations",
)
