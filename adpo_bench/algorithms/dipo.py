"""DIPO: diffusion policy fitted to Q-guided buffer actions (Yang et al.; reference v0.5 port).

The whole denoiser is the actor. Per grad step: one clipped double-Q TD step of the critic on a
minibatch, with next actions sampled by an EMA copy of the actor (``actor_target``) and scored
by an EMA copy of the critic; then, on a second minibatch, the buffer actions are pushed uphill
on min(Q1, Q2) by a few steps of an action optimizer (gradient-norm clipped, clamped to
[-1, 1]), written back into the buffer, and the actor takes one plain denoising (BC) step on
them; then both targets move by ``target_ema_rate``. As in the reference, the env is acted in
(training and evaluation) with ``actor_target``.

The double-Q TD step and the actor-critic set-up, shared with QSM and DQL, are in critics.py.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from adpo_bench.algorithms.base import AlgorithmContext, added_switch
from adpo_bench.algorithms.common import gradient_step, mean_metrics, soft_update
from adpo_bench.algorithms.critics import DoubleQActorCritic, double_q_step


def guide_actions(
    critic: nn.Module,
    obs: Tensor,
    actions: Tensor,
    make_optimizer: Callable[[list[Tensor]], torch.optim.Optimizer],
    steps: int,
    max_grad_norm: float,
) -> Tensor:
    """``steps`` optimizer steps on the actions maximising min(Q1, Q2)(s, a), each gradient clipped
    to total norm ``max_grad_norm`` over the batch and the result clamped to [-1, 1]."""
    x = actions.detach().clone().requires_grad_(True)
    optimizer = make_optimizer([x])
    for _ in range(steps):
        q1, q2 = critic(obs, x)
        (grad,) = torch.autograd.grad(-torch.min(q1, q2).sum(), x)
        x.grad = grad.contiguous()
        torch.nn.utils.clip_grad_norm_([x], max_grad_norm)
        optimizer.step()
        with torch.no_grad():
            x.clamp_(-1.0, 1.0)
    return x.detach()


@dataclass(frozen=True)
class DIPOConfig:
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    action_lr: float = 1e-4
    gamma: float | None = None
    batch_size: int = 1000
    replay_ratio: float = 64
    buffer_size: int = 1_000_000  # transitions
    n_critic_warmup_itr: int = 5
    scale_reward_factor: float = 0.01
    target_ema_rate: float = 0.005
    action_gradient_steps: int = 10
    action_grad_norm_coef: float = 0.1  # max norm = act_dim·act_steps·coef
    act_with_target: bool = True  # reference quirk: act (train and eval) with actor_target
    write_back_guided_actions: bool = True  # reference quirk: guided actions replace the buffer's
    min_sampling_denoising_std: float = 0.1
    randn_clip_value: float = 3.0
    max_grad_norm: float | None = None
    critic_dims: tuple[int, ...] = (256, 256, 256)
    # True reproduces the reference's initial noise x_K ~ N(0, I), not clamped to ±randn_clip_value as
    # the project's is (every later step's noise is clamped in both).
    reference_initial_noise: bool = added_switch()


class DIPO(DoubleQActorCritic):
    name = "dipo"
    version = 1
    roles = ("actor", "critic", "action")
    Config = DIPOConfig

    def __init__(self, ctx: AlgorithmContext) -> None:
        cfg: DIPOConfig = ctx.config
        super().__init__(ctx, capacity_steps=max(1, cfg.buffer_size // ctx.n_envs))
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.networks["actor_target"] = self.actor_target
        self.action_grad_norm = ctx.task.act_dim * ctx.task.act_steps * cfg.action_grad_norm_coef

    @torch.no_grad()
    def act(self, obs: Tensor, *, deterministic: bool) -> tuple[Tensor, dict[str, Tensor]]:
        network = self.actor_target if self.config.act_with_target else self.actor
        return self._sample(obs, deterministic, network), {}

    def _action_optimizer(self, params: list[Tensor]) -> torch.optim.Optimizer:
        return self.transient_optimizer("action", params, self.config.action_lr, eps=1e-5, weight_decay=0.0)

    def update(self, iteration: int) -> dict[str, float]:
        cfg: DIPOConfig = self.config
        train_actor = iteration >= cfg.n_critic_warmup_itr
        critic_losses: list[Tensor] = []
        actor_losses: list[Tensor] = []
        guidance: list[Tensor] = []
        for _ in range(self.n_grad_steps):
            batch = self.buffer.sample(cfg.batch_size)
            with torch.no_grad():
                next_actions = self._sample(batch["next_obs"], deterministic=False, network=self.actor_target)
            critic_losses.append(
                double_q_step(self.critic, self.critic_target, self.critic_optimizer, batch, next_actions, self.gamma)
            )
            if train_actor:
                steps, envs = self.buffer.sample_indices(cfg.batch_size)
                batch = self.buffer.gather(steps, envs)
                guided = guide_actions(
                    self.critic,
                    batch["obs"],
                    batch["actions"],
                    self._action_optimizer,
                    cfg.action_gradient_steps,
                    self.action_grad_norm,
                )
                if cfg.write_back_guided_actions:
                    self.buffer.write("actions", steps, envs, guided)
                loss = self.policy.denoising_loss(guided, batch["obs"])
                actor_losses.append(gradient_step(self.actor_optimizer, loss, self.actor, cfg.max_grad_norm))
                guidance.append((guided - batch["actions"]).abs().mean())
            soft_update(self.critic_target, self.critic, cfg.target_ema_rate)
            soft_update(self.actor_target, self.actor, cfg.target_ema_rate)
        out = {"critic_loss": float(torch.stack(critic_losses).mean()), "grad_steps": float(self.n_grad_steps)}
        return out | mean_metrics({"actor_loss": actor_losses, "action_shift": guidance})
