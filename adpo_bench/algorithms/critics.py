"""Clipped double-Q critics: the TD pieces DIPO, QSM, DQL and IDQL share, and the actor-critic
set-up of DIPO, QSM and DQL.

Both heads regress on one target with ``double_q_loss``. DIPO, QSM and DQL form it as
r + γ·min(Q1', Q2')(s', a')·(1 − terminated) with an EMA target critic (``double_q_step``);
IDQL uses its own value backup, in idql.py, and fits to it with ``fit_double_q``.
"""

from __future__ import annotations

import copy

import torch
from torch import Tensor, nn

from adpo_bench.algorithms.base import AlgorithmContext
from adpo_bench.algorithms.common import grad_steps_per_iteration, gradient_step
from adpo_bench.algorithms.replay import ReplayAlgorithm, ReplayBuffer
from adpo_bench.policy.networks import DoubleQCritic


def double_q_target(reward: Tensor, terminated: Tensor, next_q1: Tensor, next_q2: Tensor, gamma: float) -> Tensor:
    """y = r + γ·min(Q1', Q2')·(1 − terminated); a truncated episode still bootstraps."""
    return reward + gamma * torch.min(next_q1, next_q2) * (~terminated).to(reward.dtype)


def double_q_loss(q1: Tensor, q2: Tensor, target: Tensor) -> Tensor:
    """mean((Q1 − y)²) + mean((Q2 − y)²)."""
    return ((q1 - target) ** 2).mean() + ((q2 - target) ** 2).mean()


def fit_double_q(
    critic: nn.Module, optimizer: torch.optim.Optimizer, obs: Tensor, actions: Tensor, target: Tensor
) -> Tensor:
    """One step of both heads of ``critic`` at (``obs``, ``actions``) towards ``target``; returns the loss."""
    q1, q2 = critic(obs, actions)
    return gradient_step(optimizer, double_q_loss(q1, q2, target))


def double_q_step(
    critic: DoubleQCritic,
    critic_target: DoubleQCritic,
    optimizer: torch.optim.Optimizer,
    batch: dict[str, Tensor],
    next_actions: Tensor,
    gamma: float,
) -> Tensor:
    """One TD step of ``critic`` towards ``critic_target``'s clipped double-Q target; returns the loss."""
    with torch.no_grad():
        next_q1, next_q2 = critic_target(batch["next_obs"], next_actions)
        target = double_q_target(batch["reward"], batch["terminated"], next_q1, next_q2, gamma)
    return fit_double_q(critic, optimizer, batch["obs"], batch["actions"], target)


class DoubleQActorCritic(ReplayAlgorithm):
    """What DIPO, QSM and DQL build alike: the whole denoiser as the actor (``actor``), a clipped
    double-Q critic over action chunks (``critic``) with an EMA copy (``critic_target``), one
    optimizer each, and a replay buffer of ``capacity_steps`` vector steps.

    The Config needs ``actor_lr``, ``critic_lr``, ``critic_dims``, ``batch_size``, ``replay_ratio``,
    ``scale_reward_factor``, ``min_sampling_denoising_std``, ``randn_clip_value`` and ``reference_initial_noise``.
    """

    def __init__(self, ctx: AlgorithmContext, capacity_steps: int) -> None:
        super().__init__(ctx)
        cfg = self.config
        task = ctx.task
        self.policy = ctx.policy.to(self.device)
        self.actor = self.policy.network.requires_grad_(True)
        horizon = self.policy.config.horizon
        self.critic = DoubleQCritic(task.obs_dim, task.act_dim, horizon, cfg.critic_dims).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.networks = {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target}
        self.actor_optimizer = self.optimizer("actor", self.actor.parameters(), cfg.actor_lr)
        self.critic_optimizer = self.optimizer("critic", self.critic.parameters(), cfg.critic_lr)
        self.buffer = ReplayBuffer(
            capacity_steps,
            ctx.n_envs,
            task.obs_dim,
            (horizon, task.act_dim),
            self.device,
            reward_scale=cfg.scale_reward_factor,
        )
        self.gamma = ctx.gamma
        self.n_grad_steps = grad_steps_per_iteration(ctx.n_steps, ctx.n_envs, cfg.batch_size, cfg.replay_ratio)

    @torch.no_grad()
    def act(self, obs: Tensor, *, deterministic: bool) -> tuple[Tensor, dict[str, Tensor]]:
        """Act with the actor's own samples (DIPO overrides this to act with its EMA actor)."""
        return self._sample(obs, deterministic), {}

    def _sample(self, obs: Tensor, deterministic: bool, network: nn.Module | None = None, clip: bool = True) -> Tensor:
        """Actions of the policy (denoised by ``network`` if given, else the actor) with the Config's
        sampling noise; differentiable unless called under no_grad, and unclamped with ``clip=False``."""
        cfg = self.config
        actions, _ = self.policy.sample(
            obs,
            deterministic=deterministic,
            min_std=cfg.min_sampling_denoising_std,
            randn_clip=cfg.randn_clip_value,
            clip_initial=not cfg.reference_initial_noise,
            network_for_step=None if network is None else (lambda t: network),
            clip=clip,
        )
        return actions
