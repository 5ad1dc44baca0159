"""``reach``: the fast built-in task (pure numpy, no MuJoCo; seconds per cell).

A point in the plane must reach a goal. Observation: position and goal (4 numbers, divided by
the arena half-width so they lie in [-1, 1]); action: a velocity in [-1, 1]², its norm capped at
1, moving the point by up to ``SPEED`` per env step; reward: minus the distance to the goal after
each step. Episodes last ``EPISODE_STEPS`` env steps (no termination); success means ending
within ``SUCCESS_RADIUS`` of the goal.

The demonstrator is deliberately "medium": each episode it picks a speed of 25–65 % of the
maximum and a heading offset of 30–60° to the left or right, so it spirals in slowly along one of
two modes. A diffusion policy cloned from it inherits both modes and the slowness, and RL
fine-tuning has a clear way up: straighter and faster.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from adpo_bench.specs import TaskSpec
from adpo_bench.tasks.base import ChunkedVectorEnv, FloatArray, Normalization

ARENA = 1.5
SPEED = 0.06
EPISODE_STEPS = 40
ACT_STEPS = 4
SUCCESS_RADIUS = 0.1
GOAL_RADIUS = (0.5, 1.0)
START_NOISE = 0.05

# Mean returns over 4096 episodes of a uniform-random policy and of the straight full-speed
# policy; `tests/test_reach.py` recomputes both.
RANDOM_RETURN = -30.54
OPTIMAL_RETURN = -4.48


class ReachVectorEnv(ChunkedVectorEnv):
    """``n_envs`` independent point-reach episodes stepped together in numpy."""

    obs_dim = 4
    act_dim = 2

    def __init__(
        self,
        n_envs: int,
        seed: int | None = None,
        normalization: Normalization | None = None,
        act_steps: int = ACT_STEPS,
    ):
        del normalization  # the task's observations and actions are normalised by construction
        if EPISODE_STEPS % act_steps:
            raise ValueError(f"act_steps must divide the episode length {EPISODE_STEPS}")
        self.num_envs = n_envs
        self.act_steps = act_steps
        self.single_observation_space = gym.spaces.Box(-1.0, 1.0, (self.obs_dim,), np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (self.act_steps, self.act_dim), np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, n_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, n_envs)
        self.metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
        self._rng = np.random.default_rng(seed)
        self._pos = np.zeros((n_envs, 2))
        self._goal = np.zeros((n_envs, 2))
        self._t = np.zeros(n_envs, dtype=np.int64)

    def _reset_envs(self, mask: NDArray[np.bool_]) -> None:
        k = int(mask.sum())
        angle = self._rng.uniform(0.0, 2.0 * np.pi, k)
        radius = self._rng.uniform(*GOAL_RADIUS, k)
        self._goal[mask] = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
        self._pos[mask] = self._rng.normal(0.0, START_NOISE, (k, 2))
        self._t[mask] = 0

    def _obs(self) -> FloatArray:
        return (np.concatenate([self._pos, self._goal], axis=1) / ARENA).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[FloatArray, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._reset_envs(np.ones(self.num_envs, dtype=bool))
        return self._obs(), {}

    def get_state(self) -> dict[str, Any]:
        return {
            "pos": self._pos.copy(),
            "goal": self._goal.copy(),
            "t": self._t.copy(),
            "rng": self._rng.bit_generator.state,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        self._pos, self._goal, self._t = state["pos"].copy(), state["goal"].copy(), state["t"].copy()
        self._rng.bit_generator.state = state["rng"]

    def step(
        self, actions: NDArray[Any]
    ) -> tuple[FloatArray, NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict]:
        actions = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        reward = np.zeros(self.num_envs)
        for k in range(self.act_steps):
            a = actions[:, k]
            norm = np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1.0)
            self._pos = np.clip(self._pos + SPEED * a / norm, -ARENA, ARENA)
            reward -= np.linalg.norm(self._pos - self._goal, axis=1)
        self._t += self.act_steps
        truncated = self._t >= EPISODE_STEPS
        terminated = np.zeros(self.num_envs, dtype=bool)
        final_obs = self._obs()
        success = truncated & (np.linalg.norm(self._pos - self._goal, axis=1) < SUCCESS_RADIUS)
        if truncated.any():
            self._reset_envs(truncated)
        env_steps = np.full(self.num_envs, self.act_steps, dtype=np.int64)
        info = {"final_obs": final_obs, "success": success, "env_steps": env_steps}
        return self._obs(), reward, terminated, truncated, info


def demonstrator(obs: FloatArray, speed: NDArray[Any], offset: NDArray[Any], rng: np.random.Generator) -> FloatArray:
    """The medium demonstrator's action for each row of ``obs`` (one env step, not a chunk)."""
    pos, goal = obs[:, :2] * ARENA, obs[:, 2:] * ARENA
    delta = goal - pos
    dist = np.linalg.norm(delta, axis=1, keepdims=True)
    heading = np.arctan2(delta[:, 1], delta[:, 0]) + offset
    magnitude = np.minimum(speed[:, None], dist / SPEED)
    action = magnitude * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    action += rng.normal(0.0, 0.1, action.shape)
    return np.clip(action, -1.0, 1.0).astype(np.float32)


def demonstrator_episode_params(n: int, rng: np.random.Generator) -> tuple[NDArray[Any], NDArray[Any]]:
    speed = rng.uniform(0.25, 0.65, n)
    offset = np.deg2rad(rng.uniform(30.0, 60.0, n)) * rng.choice([-1.0, 1.0], n)
    return speed, offset


def make_env(n_envs: int, seed: int | None = None, normalization: Normalization | None = None) -> ReachVectorEnv:
    return ReachVectorEnv(n_envs, seed, normalization)


REACH = TaskSpec(
    name="reach",
    version=1,
    family="toy",
    obs_dim=ReachVectorEnv.obs_dim,
    act_dim=ReachVectorEnv.act_dim,
    act_steps=ACT_STEPS,
    max_episode_steps=EPISODE_STEPS,
    make_env=make_env,
    gamma=0.99,
    score_min=RANDOM_RETURN,
    score_max=OPTIMAL_RETURN,
    has_success=True,
    default_checkpoint="reach-medium-bc",
    dataset="adpo_bench/reach/medium-v0",
    normalize_from_data=False,
    pretrain={"mlp_dims": (256, 256, 256), "n_updates": 10_000},
    description="2-D point reaching a goal; medium demonstrator spirals in slowly (fast, no MuJoCo)",
)
