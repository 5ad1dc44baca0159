"""DQL: Diffusion-QL (Wang et al.; reference v0.5 port).

Per grad step, on one minibatch: a clipped double-Q TD step of the critic, with next actions
sampled from the current policy and scored by an EMA target critic; then one actor step on
BC + η·q_loss, where a_new is drawn through all K denoising steps with gradient (and, as in
the reference, not clamped to [-1, 1]) and q_loss = −Q_i(s, a_new).mean() / |Q_j(s, a_new)|.mean()
(detached), the heads (i, j) = (1, 2) or (2, 1) with probability ½ each. The BC term is the
denoising loss on the buffer actions, as in the original Diffusion-QL; ``bc_on_own_samples``
computes it on a_new instead, as the reference port does. The actor steps only after
``n_critic_warmup_itr``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from adpo_bench.algorithms.base import AlgorithmContext, added_switch
from adpo_bench.algorithms.common import gradient_step, soft_update
from adpo_bench.algorithms.critics import DoubleQActorCritic, double_q_step


def dql_q_loss(q1: Tensor, q2: Tensor, swap: Tensor) -> Tensor:
    """−Q1.mean()/|Q2|.mean(), or −Q2.mean()/|Q1|.mean() where ``swap``; the normaliser detached."""
    first = -q1.mean() / q2.abs().mean().detach()
    second = -q2.mean() / q1.abs().mean().detach()
    return torch.where(swap, second, first)


@dataclass(frozen=True)
class DQLConfig:
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    gamma: float | None = None
    batch_size: int = 1000
    replay_ratio: float = 16
    buffer_size: int = 1_000_000  # transitions
    n_critic_warmup_itr: int = 5
    scale_reward_factor: float = 0.01
    target_ema_rate: float = 0.005
    eta: float = 1.0
    bc_on_own_samples: bool = False  # True reproduces the reference port's BC on a_new
    min_sampling_denoising_std: float = 0.1
    randn_clip_value: float = 3.0
    max_grad_norm: float | None = None
    critic_dims: tuple[int, ...] = (256, 256, 256)
    # True reproduces the reference's initial noise x_K ~ N(0, I), not clamped to ±randn_clip_value as
    # the project's is (every later step's noise is clamped in both).
    reference_initial_noise: bool = added_switch()


class DQL(DoubleQActorCritic):
    name = "dql"
    version = 1
    roles = ("actor", "critic")
    Config = DQLConfig

    def __init__(self, ctx: AlgorithmContext) -> None:
        super().__init__(ctx, capacity_steps=max(1, ctx.config.buffer_size // ctx.n_envs))

    def _actor_loss(self, obs: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
        cfg: DQLConfig = self.config
        # a_new carries the gradient of all K denoising steps; as in the reference it is not clamped
        # to [-1, 1], which would zero the gradient of every coordinate out of range
        new_actions = self._sample(obs, deterministic=False, clip=False)
        bc_loss = self.policy.denoising_loss(new_actions if cfg.bc_on_own_samples else actions, obs)
        self.critic.requires_grad_(False)
        q1, q2 = self.critic(obs, new_actions)
        self.critic.requires_grad_(True)
        q_loss = dql_q_loss(q1, q2, swap=torch.rand((), device=obs.device) < 0.5)
        return bc_loss, q_loss

    def update(self, iteration: int) -> dict[str, float]:
        cfg: DQLConfig = self.config
        train_actor = iteration >= cfg.n_critic_warmup_itr
        critic_losses: list[Tensor] = []
        actor_losses: list[Tensor] = []
        for _ in range(self.n_grad_steps):
            batch = self.buffer.sample(cfg.batch_size)
            with torch.no_grad():
                next_actions = self._sample(batch["next_obs"], deterministic=False)
            critic_losses.append(
                double_q_step(self.critic, self.critic_target, self.critic_optimizer, batch, next_actions, self.gamma)
            )
            if train_actor:
                bc_loss, q_loss = self._actor_loss(batch["obs"], batch["actions"])
                gradient_step(self.actor_optimizer, bc_loss + cfg.eta * q_loss, self.actor, cfg.max_grad_norm)
                actor_losses.append(torch.stack([bc_loss.detach(), q_loss.detach()]))
            soft_update(self.critic_target, self.critic, cfg.target_ema_rate)
        out = {"critic_loss": float(torch.stack(critic_losses).mean()), "grad_steps": float(self.n_grad_steps)}
        if actor_losses:
            bc, q = torch.stack(actor_losses).mean(dim=0).tolist()
            out.update(bc_loss=bc, q_loss=q)
        return out
