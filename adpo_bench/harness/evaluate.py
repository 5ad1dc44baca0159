"""Evaluate a pre-trained checkpoint as it is, with the harness's evaluation protocol."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor

from adpo_bench import registry
from adpo_bench.checkpoints.io import load_checkpoint
from adpo_bench.harness.rollout import EnvPool
from adpo_bench.policy.diffusion import DiffusionPolicy


class PolicyActor:
    """A pre-trained policy seen as an actor: DDPM sampling, the reference's evaluation settings."""

    def __init__(self, policy: DiffusionPolicy) -> None:
        self.policy = policy

    @torch.no_grad()
    def act(self, obs: Tensor, *, deterministic: bool) -> tuple[Tensor, dict[str, Tensor]]:
        actions, _ = self.policy.sample(obs, deterministic=deterministic)
        return actions, {}


def evaluate_checkpoint(name: str, *, episodes: int = 20, seed: int = 0) -> dict[str, Any]:
    """Mean and std of the return over ``episodes`` full episodes (one per env) of ``name``."""
    spec = registry.checkpoints.get(name)
    task = registry.tasks.get(spec.task)
    policy, normalization = load_checkpoint(spec, task)
    envs = EnvPool(task.make_env, episodes, normalization)
    torch.manual_seed(seed)
    try:
        stats = envs.evaluate(PolicyActor(policy), seed, math.ceil(task.max_episode_steps / task.act_steps) + 1)
    finally:
        envs.close()
    returns = np.asarray(stats.returns)
    return {
        "checkpoint": name,
        "task": task.name,
        "episodes": len(returns),
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "normalized_score": task.normalized_score(float(returns.mean())),
        "episode_length_mean": float(np.mean(stats.lengths)),
        "success_rate": float(np.mean(stats.successes)) if task.has_success else None,
    }
