"""DRWR: reward-weighted regression of a diffusion policy on its own on-policy episodes.

As the DPPO reference's ``TrainRWRDiffusionAgent`` (v0.5 gym configs: lr 1e-4, β 10, weights capped
at 100, batch 1000, 16 epochs, exploration noise std ≥ 0.1), written for adpo_bench's loop: each
iteration keeps the episodes that both start and end inside it (a training episode continues across
iterations, so one already running when the iteration starts, or still running at its end, is left
out), gives every step the return from it to its episode's end, normalises those returns over the
iteration (mean 0, std + 1e-3), weights each step by exp(β·return) capped at ``max_reward_weight``,
and regresses the whole ε-network on the executed action chunks with the denoising loss times that
weight. One optimizer role: ``actor``, the network itself.

The reference discounts each reward by γ^(t − episode start), not by γ^(t' − t) from the step it
is credited to; ``discount_from_start = true`` (the default) reproduces that, false gives the usual
return-to-go.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from adpo_bench.algorithms.base import Algorithm, AlgorithmContext, Transition


@dataclass(frozen=True)
class DRWRConfig:
    actor_lr: float = 1e-4
    gamma: float | None = None  # None: the task's
    beta: float = 10.0
    max_reward_weight: float = 100.0
    batch_size: int = 1000
    update_epochs: int = 16
    min_sampling_denoising_std: float = 0.1
    randn_clip_value: float = 3.0
    max_grad_norm: float | None = None
    discount_from_start: bool = True


def episode_returns(
    rewards: Tensor, dones: Tensor, fresh: Tensor, gamma: float, *, discount_from_start: bool = True
) -> tuple[Tensor, Tensor, int]:
    """Returns of the steps of the episodes that start and end inside a (T, n_envs) rollout.

    ``fresh[e]`` says env e starts an episode at step 0 (it had just ended one). Gives (returns, mask,
    number of episodes), ``returns`` and ``mask`` (T, n_envs), the mask true on the steps of complete
    episodes."""
    steps, n_envs = rewards.shape
    returns = torch.zeros_like(rewards, dtype=torch.float64)
    mask = torch.zeros_like(dones, dtype=torch.bool)
    episodes = 0
    for env in range(n_envs):
        start: int | None = 0 if bool(fresh[env]) else None
        for t in range(steps):
            if not bool(dones[t, env]):
                continue
            if start is not None:
                span = torch.arange(t - start + 1, dtype=torch.float64)
                r = rewards[start : t + 1, env].double()
                if discount_from_start:
                    credited = torch.flip(torch.cumsum(torch.flip(r * gamma**span, [0]), 0), [0])
                else:
                    credited = torch.empty_like(r)
                    running = 0.0
                    for i in range(len(r) - 1, -1, -1):
                        running = float(r[i]) + gamma * running
                        credited[i] = running
                returns[start : t + 1, env] = credited
                mask[start : t + 1, env] = True
                episodes += 1
            start = t + 1
    return returns, mask, episodes


class DRWR(Algorithm):
    name = "drwr"
    version = 1
    roles = ("actor",)
    Config = DRWRConfig

    def __init__(self, ctx: AlgorithmContext) -> None:
        super().__init__(ctx)
        cfg: DRWRConfig = self.config
        self.policy = ctx.policy.to(self.device)
        self.networks = {"actor": self.policy.network}
        self.actor_optimizer = self.optimizer("actor", self.policy.network.parameters(), cfg.actor_lr)
        self.gamma = ctx.gamma
        # whether each env starts a fresh episode at the next iteration's first step (the harness resets
        # every env before the first iteration)
        self.fresh = torch.ones(ctx.n_envs, dtype=torch.bool)
        self._rollout: list[Transition] = []

    @torch.no_grad()
    def act(self, obs: Tensor, *, deterministic: bool) -> tuple[Tensor, dict[str, Tensor]]:
        cfg: DRWRConfig = self.config
        actions, _ = self.policy.sample(
            obs, deterministic=deterministic, min_std=cfg.min_sampling_denoising_std, randn_clip=cfg.randn_clip_value
        )
        return actions, {}

    def observe(self, transition: Transition) -> None:
        self._rollout.append(transition)

    def update(self, iteration: int) -> dict[str, float]:
        cfg: DRWRConfig = self.config
        steps, self._rollout = self._rollout, []
        rewards = torch.stack([s.reward for s in steps]).cpu()
        dones = torch.stack([s.terminated | s.truncated for s in steps]).cpu()
        returns, mask, episodes = episode_returns(
            rewards, dones, self.fresh, self.gamma, discount_from_start=cfg.discount_from_start
        )
        self.fresh = dones[-1].clone()
        if episodes == 0:
            return {"episodes": 0.0, "grad_steps": 0.0}
        where = mask.to(self.device)
        obs = torch.stack([s.obs for s in steps])[where]
        actions = torch.stack([s.actions for s in steps])[where]
        credited = returns[mask]
        credited = (credited - credited.mean()) / (credited.std(unbiased=False) + 1e-3)
        weights = torch.exp(cfg.beta * credited).clamp_(max=cfg.max_reward_weight).float().to(self.device)

        total = len(weights)
        batch_size = min(cfg.batch_size, total)
        losses: list[Tensor] = []
        for _ in range(cfg.update_epochs):
            order = torch.randperm(total, device=self.device)
            for b in range(max(1, total // batch_size)):
                idx = order[b * batch_size : (b + 1) * batch_size]
                per_sample = self.policy.denoising_loss(actions[idx], obs[idx], reduction="none")
                loss = (per_sample * weights[idx]).mean()
                self.actor_optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.max_grad_norm is not None:
                    torch.nn.utils.clip_grad_norm_(self.policy.network.parameters(), cfg.max_grad_norm)
                self.actor_optimizer.step()
                losses.append(loss.detach())
        return {
            "loss": float(torch.stack(losses).mean()),
            "episodes": float(episodes),
            "weight_mean": float(weights.mean()),
            "grad_steps": float(len(losses)),
        }

    def extra_state(self) -> dict[str, Any]:
        return {"fresh": self.fresh.clone()}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        self.fresh = state["fresh"].clone()
