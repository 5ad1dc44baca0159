"""QSM: Q-score matching for a diffusion policy (Psenka et al.; reference v0.5 port).

Per grad step, on one minibatch: a clipped double-Q TD step of the critic, with next actions
sampled (with noise) from the current policy and scored by an EMA target critic; then the
ε-network is regressed so that −ε_θ(x_t, t, s) matches ``q_grad_coeff`` times the mean over the
two Q heads of ∇ₓQ(s, x) at x = x_t, the *noised* buffer action q_sample(a, t, ε), t ~ U{0..K−1}.
Evaluating the score at the noised action (not at the clean one, as the paper's algorithm box
reads) follows the reference code; the actor steps only after ``n_critic_warmup_itr``.
``reference_obs_copy`` reproduces the reference's rollout: after a truncation the policy acts once on
the ended episode's final state (harness/rollout.py, ``act_on_final_obs``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from adpo_bench.algorithms.base import AlgorithmContext, added_switch
from adpo_bench.algorithms.common import gradient_step, mean_metrics, soft_update
from adpo_bench.algorithms.critics import DoubleQActorCritic, double_q_step


def mean_q_gradient(critic: nn.Module, obs: Tensor, actions: Tensor) -> Tensor:
    """(∇ₐQ1 + ∇ₐQ2)/2 at ``actions``, per sample, without gradient to the critic's parameters."""
    x = actions.detach().requires_grad_(True)
    q1, q2 = critic(obs, x)
    (grad,) = torch.autograd.grad((q1.sum() + q2.sum()) / 2, x)
    return grad


def qsm_actor_loss(eps_pred: Tensor, q_grad: Tensor, q_grad_coeff: float) -> Tensor:
    """mse(−ε_θ, c·∇Q): the denoising direction −ε is matched to the scaled Q score."""
    return F.mse_loss(-eps_pred, q_grad_coeff * q_grad)


@dataclass(frozen=True)
class QSMConfig:
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    gamma: float | None = None
    batch_size: int = 1000
    replay_ratio: float = 16
    buffer_size: int = 25_000  # vector steps
    n_critic_warmup_itr: int = 5
    scale_reward_factor: float = 0.01
    critic_tau: float = 0.005
    q_grad_coeff: float = 10.0
    min_sampling_denoising_std: float = 0.1
    randn_clip_value: float = 3.0
    max_grad_norm: float | None = None
    critic_dims: tuple[int, ...] = (256, 256, 256)
    # True reproduces the reference's initial noise x_K ~ N(0, I), not clamped to ±randn_clip_value as
    # the project's is (every later step's noise is clamped in both).
    reference_initial_noise: bool = added_switch()
    # True reproduces the reference's shallow copy of the observation: after a truncation the policy acts
    # once on the ended episode's final state, and that step is stored from it as a non-terminal transition.
    reference_obs_copy: bool = added_switch()


class QSM(DoubleQActorCritic):
    name = "qsm"
    version = 1
    roles = ("actor", "critic")
    Config = QSMConfig

    @property
    def acts_on_final_obs(self) -> bool:
        return bool(self.config.reference_obs_copy)

    def __init__(self, ctx: AlgorithmContext) -> None:
        super().__init__(ctx, capacity_steps=ctx.config.buffer_size)

    def _actor_loss(self, obs: Tensor, actions: Tensor) -> Tensor:
        t = torch.randint(0, self.policy.denoising_steps, (actions.shape[0],), device=actions.device)
        x_t = self.policy.q_sample(actions, t, torch.randn_like(actions))
        q_grad = mean_q_gradient(self.critic, obs, x_t)
        return qsm_actor_loss(self.actor(x_t, t, obs), q_grad, self.config.q_grad_coeff)

    def update(self, iteration: int) -> dict[str, float]:
        cfg: QSMConfig = self.config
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
                loss = self._actor_loss(batch["obs"], batch["actions"])
                actor_losses.append(gradient_step(self.actor_optimizer, loss, self.actor, cfg.max_grad_norm))
            soft_update(self.critic_target, self.critic, cfg.critic_tau)
        out = {"critic_loss": float(torch.stack(critic_losses).mean()), "grad_steps": float(self.n_grad_steps)}
        return out | mean_metrics({"actor_loss": actor_losses})
