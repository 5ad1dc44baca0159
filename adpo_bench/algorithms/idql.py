"""IDQL: implicit diffusion Q-learning (reference v0.5, §5.3).

Three learners share each replay minibatch, in the reference's order:

* V(s) fits the ``expectile`` (0.8) of min(Q₁', Q₂')(s, a) with the EMA target critic Q';
* Q₁, Q₂ regress on r + γ·V(s')·(1 − terminated); Q' ← (1 − τ)·Q' + τ·Q after each step;
* the whole denoiser takes the plain (unweighted) denoising loss on buffer actions, once the
  ``n_critic_warmup_itr`` critic-only iterations are over.

The policy improves only through action selection: ``num_sample`` candidates per observation,
of which evaluation takes the argmax of min(Q₁', Q₂') and training draws one with weight
``exploration_weight`` where min(Q₁', Q₂') − V > 0 and 1 − ``exploration_weight`` elsewhere.

``reference_obs_copy`` reproduces the reference's rollout: after a truncation the policy acts once on
the ended episode's final state (harness/rollout.py, ``act_on_final_obs``).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
from torch import Tensor

from adpo_bench.algorithms.base import AlgorithmContext, added_switch
from adpo_bench.algorithms.common import grad_steps_per_iteration, gradient_step, mean_metrics, soft_update
from adpo_bench.algorithms.critics import fit_double_q
from adpo_bench.algorithms.replay import ReplayAlgorithm, ReplayBuffer
from adpo_bench.policy.networks import DoubleQCritic, ValueCritic


@dataclass(frozen=True)
class IDQLConfig:
    actor_lr: float = 1e-4
    critic_q_lr: float = 1e-3
    critic_v_lr: float = 1e-3
    gamma: float | None = None
    critic_tau: float = 0.001
    expectile: float = 0.8
    num_sample: int = 20
    use_expectile_exploration: bool = True
    exploration_weight: float = 0.7
    batch_size: int = 1000
    replay_ratio: float = 128
    buffer_size: int = 25_000
    n_critic_warmup_itr: int = 5
    scale_reward_factor: float = 0.01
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


def expectile_loss(diff: Tensor, tau: float) -> Tensor:
    """mean(|τ − 1[diff < 0]|·diff²): τ for positive residuals, 1 − τ for the rest."""
    weight = torch.where(diff > 0, tau, 1.0 - tau)
    return (weight * diff**2).mean()


def value_backup(reward: Tensor, terminated: Tensor, next_v: Tensor, gamma: float) -> Tensor:
    """r + γ·V(s')·(1 − terminated)."""
    return reward + gamma * next_v * (~terminated).to(next_v.dtype)


def exploration_weights(advantages: Tensor, weight: float) -> Tensor:
    """Unnormalised selection weights: ``weight`` where the advantage is positive, else 1 − ``weight``."""
    return torch.where(advantages > 0, weight, 1.0 - weight)


class IDQL(ReplayAlgorithm):
    name = "idql"
    version = 1
    roles = ("actor", "critic_q", "critic_v")
    Config = IDQLConfig

    @property
    def acts_on_final_obs(self) -> bool:
        return bool(self.config.reference_obs_copy)

    def __init__(self, ctx: AlgorithmContext) -> None:
        super().__init__(ctx)
        cfg: IDQLConfig = self.config
        if not 0.0 < cfg.exploration_weight < 1.0:
            raise ValueError(f"idql: exploration_weight must lie in (0, 1), got {cfg.exploration_weight}")
        task = ctx.task
        self.policy = ctx.policy.to(self.device)
        self.policy.network.requires_grad_(True)
        self.critic_q = DoubleQCritic(task.obs_dim, task.act_dim, task.act_steps, cfg.critic_dims).to(self.device)
        self.critic_q_target = copy.deepcopy(self.critic_q).requires_grad_(False)
        self.critic_v = ValueCritic(task.obs_dim, cfg.critic_dims).to(self.device)
        self.networks = {
            "actor": self.policy.network,
            "critic_q": self.critic_q,
            "critic_q_target": self.critic_q_target,
            "critic_v": self.critic_v,
        }
        self.actor_optimizer = self.optimizer("actor", self.policy.network.parameters(), cfg.actor_lr)
        self.critic_q_optimizer = self.optimizer("critic_q", self.critic_q.parameters(), cfg.critic_q_lr)
        self.critic_v_optimizer = self.optimizer("critic_v", self.critic_v.parameters(), cfg.critic_v_lr)
        self.buffer = ReplayBuffer(
            cfg.buffer_size,
            ctx.n_envs,
            task.obs_dim,
            (task.act_steps, task.act_dim),
            self.device,
            reward_scale=cfg.scale_reward_factor,
        )
        self.gamma = ctx.gamma
        self.n_grad_steps = grad_steps_per_iteration(ctx.n_steps, ctx.n_envs, cfg.batch_size, cfg.replay_ratio)

    def _sample(self, batch_size: int) -> dict[str, Tensor]:
        """A uniform minibatch, its random numbers mapped to transitions in time order (oldest step
        first): a checkpoint round trip keeps that order, so the same numbers pick the same transitions."""
        buf = self.buffer
        flat = torch.randint(0, len(buf), (batch_size,), device=self.device)
        oldest = buf.position if buf.size == buf.capacity else 0
        return buf.gather((oldest + flat // buf.n_envs) % buf.capacity, flat % buf.n_envs)

    def _target_q(self, obs: Tensor, actions: Tensor) -> Tensor:
        return torch.min(*self.critic_q_target(obs, actions))

    # --- rollout ---------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs: Tensor, *, deterministic: bool) -> tuple[Tensor, dict[str, Tensor]]:
        cfg: IDQLConfig = self.config
        n, s = obs.shape[0], cfg.num_sample
        repeated = obs.repeat(s, 1)  # row k·n + b is candidate k of observation b
        candidates, _ = self.policy.sample(
            repeated,
            deterministic=deterministic,
            min_std=cfg.min_sampling_denoising_std,
            randn_clip=cfg.randn_clip_value,
            clip_initial=not cfg.reference_initial_noise,
        )
        q = self._target_q(repeated, candidates).view(s, n)
        if deterministic or not cfg.use_expectile_exploration:
            choice = q.argmax(dim=0)
        else:
            advantages = q - self.critic_v(repeated).view(s, n)
            weights = exploration_weights(advantages, cfg.exploration_weight)
            choice = torch.multinomial(weights.T, 1).squeeze(1)
        chosen = candidates.view(s, n, *candidates.shape[1:])[choice, torch.arange(n, device=obs.device)]
        return chosen, {}

    # --- update ----------------------------------------------------------------------------
    def update(self, iteration: int) -> dict[str, float]:
        cfg: IDQLConfig = self.config
        train_actor = iteration >= cfg.n_critic_warmup_itr
        v_losses: list[Tensor] = []
        q_losses: list[Tensor] = []
        actor_losses: list[Tensor] = []
        for _ in range(self.n_grad_steps):
            batch = self._sample(cfg.batch_size)
            obs, actions = batch["obs"], batch["actions"]

            with torch.no_grad():
                target_q = self._target_q(obs, actions)
            v_loss = expectile_loss(target_q - self.critic_v(obs), cfg.expectile)
            v_losses.append(gradient_step(self.critic_v_optimizer, v_loss))

            with torch.no_grad():
                next_v = self.critic_v(batch["next_obs"])
                backup = value_backup(batch["reward"], batch["terminated"], next_v, self.gamma)
            q_losses.append(fit_double_q(self.critic_q, self.critic_q_optimizer, obs, actions, backup))
            soft_update(self.critic_q_target, self.critic_q, cfg.critic_tau)

            if train_actor:
                actor_loss = self.policy.denoising_loss(actions, obs)
                actor_losses.append(
                    gradient_step(self.actor_optimizer, actor_loss, self.policy.network, cfg.max_grad_norm)
                )

        out = {
            "grad_steps": float(len(q_losses)),
            "actor_grad_steps": float(len(actor_losses)),
            "buffer_transitions": float(len(self.buffer)),
        }
        return out | mean_metrics({"v_loss": v_losses, "q_loss": q_losses, "actor_loss": actor_losses})
