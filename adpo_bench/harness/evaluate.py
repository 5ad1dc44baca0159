"""Evaluate a pre-trained checkpoint as it is, under one of two protocols.

* ``episodes`` (the project's, the default): one complete episode per env, from a reset with the
  given seed, with the reference's evaluation sampling (DDPM, std clipped at 1e-3, no noise at the
  last step); every env contributes exactly one return.
* ``dppo`` (the DPPO reference's evaluation iteration, to compare with its published numbers):
  ``n_envs`` envs reset once, then a window of ``window`` chunk steps with the same deterministic
  sampling in which the envs reset themselves as their episodes end; the returns of the episodes
  that finish inside the window are averaged (episodes still running when it closes are dropped,
  which favours short episodes). The reference's gym configs use 40 envs and a 500-step window.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor

from adpo_bench import registry
from adpo_bench.checkpoints.io import load_checkpoint
from adpo_bench.harness.rollout import EnvPool, EpisodeStats
from adpo_bench.policy.diffusion import DiffusionPolicy
from adpo_bench.specs import TaskSpec
from adpo_bench.tasks.base import Normalization

PROTOCOLS = ("episodes", "dppo")
DPPO_ENVS = 40
DPPO_WINDOW = 500


class PolicyActor:
    """A pre-trained policy seen as an actor: DDPM sampling, the reference's evaluation settings."""

    def __init__(self, policy: DiffusionPolicy) -> None:
        self.policy = policy

    @torch.no_grad()
    def act(self, obs: Tensor, *, deterministic: bool) -> tuple[Tensor, dict[str, Tensor]]:
        actions, _ = self.policy.sample(obs, deterministic=deterministic)
        return actions, {}


def windowed_episodes(
    actor: PolicyActor, task: TaskSpec, normalization: Normalization, *, n_envs: int, window: int, seed: int
) -> EpisodeStats:
    """The episodes that finish inside ``window`` deterministic chunk steps of ``n_envs`` envs reset with ``seed``."""
    env = task.make_env(n_envs, None, normalization)
    stats = EpisodeStats()
    running = np.zeros(n_envs)
    length = np.zeros(n_envs, dtype=np.int64)
    try:
        obs, _ = env.reset(seed=seed)
        for _ in range(window):
            actions, _ = actor.act(torch.from_numpy(obs), deterministic=True)
            obs, reward, terminated, truncated, info = env.step(actions.numpy())
            running += reward
            length += info["env_steps"]
            done = np.asarray(terminated) | np.asarray(truncated)
            for i in np.flatnonzero(done):
                stats.returns.append(float(running[i]))
                stats.lengths.append(int(length[i]))
                stats.successes.append(bool(info["success"][i]))
            running[done] = 0.0
            length[done] = 0
    finally:
        env.close()
    return stats


def evaluate_checkpoint(
    name: str,
    *,
    episodes: int = 20,
    seed: int = 0,
    protocol: str = "episodes",
    n_envs: int = DPPO_ENVS,
    window: int = DPPO_WINDOW,
) -> dict[str, Any]:
    """Mean and std of the return of ``name`` under ``protocol`` (see the module docstring).

    Under ``dppo`` no episode may finish inside the window; then the means are None."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown evaluation protocol {protocol!r}; known: {', '.join(PROTOCOLS)}")
    spec = registry.checkpoints.get(name)
    task = registry.tasks.get(spec.task)
    policy, normalization = load_checkpoint(spec, task)
    torch.manual_seed(seed)
    if protocol == "dppo":
        stats = windowed_episodes(PolicyActor(policy), task, normalization, n_envs=n_envs, window=window, seed=seed)
        setting: dict[str, Any] = {"n_envs": n_envs, "window": window}
    else:
        envs = EnvPool(task.make_env, episodes, normalization)
        try:
            stats = envs.evaluate(PolicyActor(policy), seed, math.ceil(task.max_episode_steps / task.act_steps) + 1)
        finally:
            envs.close()
        setting = {"n_envs": episodes}
    returns = np.asarray(stats.returns)
    finished = len(returns) > 0
    mean = float(returns.mean()) if finished else None
    return {
        "checkpoint": name,
        "task": task.name,
        "protocol": protocol,
        **setting,
        "episodes": len(returns),
        "return_mean": mean,
        "return_std": float(returns.std()) if finished else None,
        "normalized_score": task.normalized_score(mean) if mean is not None else None,
        "episode_length_mean": float(np.mean(stats.lengths)) if finished else None,
        "success_rate": float(np.mean(stats.successes)) if task.has_success and finished else None,
    }
