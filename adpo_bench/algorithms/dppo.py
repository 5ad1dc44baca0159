"""DPPO: PPO over the denoising chain of a diffusion policy (Ren et al.; reference v0.5).

A copy of the pre-trained ε-network (``actor_ft``) denoises the last ``ft_denoising_steps``
steps; the frozen original denoises the earlier ones. Each recorded chain step is a PPO
"action" with the clipped surrogate, its advantage discounted by ``gamma_denoising`` per
denoising step away from the final one and its clip range interpolated exponentially from
``clip_ploss_coef_base`` (noisiest step) to ``clip_ploss_coef`` (final step). A V critic gives
GAE advantages of running-std-scaled rewards. One backward of pg_loss + vf_coef·v_loss per
minibatch; the actor steps only after ``n_critic_warmup_itr`` iterations.

GAE bootstraps a truncated step from V of its own final state and stops its trace at every
episode end. ``reference_truncation_bootstrap`` reproduces the reference instead: a truncated step
bootstraps from V of the next episode's first state and the trace runs on across it (only a
termination stops it), at the rollout's last step too where the rollout records what the envs
continue from (the harness's does).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from adpo_bench.algorithms.base import Algorithm, AlgorithmContext, Transition, added_switch
from adpo_bench.algorithms.common import RunningRewardScaler, batched, gae, reference_next_values
from adpo_bench.policy.networks import ValueCritic


@dataclass(frozen=True)
class DPPOConfig:
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    gamma: float | None = None
    gae_lambda: float = 0.95
    ft_denoising_steps: int = 10
    batch_size: int = 5000
    update_epochs: int = 5
    clip_ploss_coef: float = 0.01
    clip_ploss_coef_base: float = 0.01
    clip_ploss_coef_rate: float = 3.0
    gamma_denoising: float = 0.99
    vf_coef: float = 0.5
    target_kl: float | None = 1.0
    n_critic_warmup_itr: int = 0
    min_sampling_denoising_std: float = 0.1
    min_logprob_denoising_std: float = 0.1
    randn_clip_value: float = 3.0
    reward_scale_running: bool = True
    reward_scale_const: float = 1.0
    norm_adv: bool = True
    max_grad_norm: float | None = None
    critic_dims: tuple[int, ...] = (256, 256, 256)
    # True reproduces the reference's initial noise x_K ~ N(0, I), not clamped to ±randn_clip_value as
    # the project's is (every later step's noise is clamped in both).
    reference_initial_noise: bool = added_switch()
    logprob_batch_size: int = 10_000
    # True reproduces the reference's GAE at truncations (see the module docstring).
    reference_truncation_bootstrap: bool = False
    # True reproduces the reference's running reward scaler: one variance update per iteration, its
    # summed squares divided by the count - 1 (RunningRewardScaler).
    reference_reward_scaler: bool = added_switch()


class DPPO(Algorithm):
    name = "dppo"
    version = 1
    roles = ("actor", "critic")
    Config = DPPOConfig

    def __init__(self, ctx: AlgorithmContext) -> None:
        super().__init__(ctx)
        cfg: DPPOConfig = self.config
        if not 1 <= cfg.ft_denoising_steps <= ctx.policy.denoising_steps:
            raise ValueError(f"dppo: ft_denoising_steps must lie in [1, {ctx.policy.denoising_steps}]")
        self.policy = ctx.policy.to(self.device)
        self.policy.network.requires_grad_(False)
        self.actor_ft = copy.deepcopy(self.policy.network).requires_grad_(True)
        self.critic = ValueCritic(ctx.task.obs_dim, cfg.critic_dims).to(self.device)
        self.networks = {"actor_ft": self.actor_ft, "critic": self.critic}
        self.actor_optimizer = self.optimizer("actor", self.actor_ft.parameters(), cfg.actor_lr)
        self.critic_optimizer = self.optimizer("critic", self.critic.parameters(), cfg.critic_lr)
        self.reward_scaler = RunningRewardScaler(ctx.n_envs, device=self.device, reference=cfg.reference_reward_scaler)
        self.gamma = ctx.gamma
        k = cfg.ft_denoising_steps
        steps_from_final = torch.arange(k - 1, -1, -1, dtype=torch.float32)
        self.denoising_discount = (cfg.gamma_denoising**steps_from_final).to(self.device)
        self.clip_coef = self._clip_schedule(k).to(self.device)
        self._rollout: list[Transition] = []

    def _clip_schedule(self, k: int) -> Tensor:
        cfg: DPPOConfig = self.config
        if k == 1:
            return torch.tensor([cfg.clip_ploss_coef])
        frac = torch.arange(k, dtype=torch.float32) / (k - 1)
        rate = cfg.clip_ploss_coef_rate
        growth = (torch.exp(rate * frac) - 1) / (math.exp(rate) - 1)
        return cfg.clip_ploss_coef_base + (cfg.clip_ploss_coef - cfg.clip_ploss_coef_base) * growth

    def _network_for_step(self, t: int) -> torch.nn.Module:
        return self.actor_ft if t < self.config.ft_denoising_steps else self.policy.network

    # --- rollout ---------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs: Tensor, *, deterministic: bool) -> tuple[Tensor, dict[str, Tensor]]:
        cfg: DPPOConfig = self.config
        actions, chain = self.policy.sample(
            obs,
            deterministic=deterministic,
            min_std=cfg.min_sampling_denoising_std,
            randn_clip=cfg.randn_clip_value,
            clip_initial=not cfg.reference_initial_noise,
            network_for_step=self._network_for_step,
            record_last=0 if deterministic else cfg.ft_denoising_steps,
        )
        return actions, ({} if chain is None else {"chains": chain})

    def observe(self, transition: Transition) -> None:
        self._rollout.append(transition)

    def _log_probs(self, chains: Tensor, obs: Tensor) -> Tensor:
        return self.policy.chain_log_prob(chains, obs, self.actor_ft, min_std=self.config.min_logprob_denoising_std)

    # --- update ----------------------------------------------------------------------------
    def update(self, iteration: int) -> dict[str, float]:
        cfg: DPPOConfig = self.config
        steps, self._rollout = self._rollout, []
        obs = torch.stack([s.obs for s in steps])  # (T, n, obs_dim)
        next_obs = torch.stack([s.next_obs for s in steps])
        chains = torch.stack([s.extras["chains"] for s in steps])  # (T, n, k + 1, Ta, Da)
        rewards = torch.stack([s.reward for s in steps]).float()
        terminated = torch.stack([s.terminated for s in steps])
        truncated = torch.stack([s.truncated for s in steps])
        T, n = rewards.shape
        flat_obs = obs.reshape(T * n, -1)
        flat_chains = chains.reshape(T * n, *chains.shape[2:])

        bs = cfg.logprob_batch_size
        values = batched(self.critic, flat_obs, batch_size=bs).view(T, n)
        next_values = batched(self.critic, next_obs.reshape(T * n, -1), batch_size=bs).view(T, n)
        old_log_probs = batched(self._log_probs, flat_chains, flat_obs, batch_size=bs)
        if cfg.reward_scale_running:
            rewards = self.reward_scaler(rewards, terminated | truncated)
        rewards = rewards * cfg.reward_scale_const
        trace_cut = truncated
        if cfg.reference_truncation_bootstrap:
            last = steps[-1].continuation_obs
            last_continuation = None if last is None else batched(self.critic, last, batch_size=bs)
            next_values = reference_next_values(values, next_values, truncated, last_continuation)
            trace_cut = torch.zeros_like(truncated)
        advantages = gae(rewards, values, next_values, terminated, trace_cut, self.gamma, cfg.gae_lambda)
        returns = (advantages + values).reshape(-1)
        advantages = advantages.reshape(-1)
        values = values.reshape(-1)

        total = T * n
        batch_size = min(cfg.batch_size, total)
        stats: dict[str, list[float]] = {"pg_loss": [], "v_loss": [], "approx_kl": [], "clipfrac": []}
        stop = False
        for _ in range(cfg.update_epochs):
            order = torch.randperm(total, device=self.device)
            for start in range(0, total - batch_size + 1, batch_size):
                idx = order[start : start + batch_size]
                pg_loss, v_loss, approx_kl, clipfrac = self._loss(
                    flat_obs[idx], flat_chains[idx], returns[idx], advantages[idx], old_log_probs[idx]
                )
                loss = pg_loss + cfg.vf_coef * v_loss
                self.actor_optimizer.zero_grad(set_to_none=True)
                self.critic_optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.max_grad_norm is not None:
                    torch.nn.utils.clip_grad_norm_(self.actor_ft.parameters(), cfg.max_grad_norm)
                if iteration >= cfg.n_critic_warmup_itr:
                    self.actor_optimizer.step()
                self.critic_optimizer.step()
                for key, value in zip(stats, (pg_loss.item(), v_loss.item(), approx_kl, clipfrac), strict=True):
                    stats[key].append(value)
                if cfg.target_kl is not None and approx_kl > cfg.target_kl:
                    stop = True
                    break
            if stop:
                break
        explained = 1.0 - torch.var(returns - values) / (torch.var(returns) + 1e-8)
        out = {k: sum(v) / len(v) for k, v in stats.items() if v}
        out.update(explained_variance=float(explained), grad_steps=float(len(stats["pg_loss"])))
        return out

    def _loss(
        self, obs: Tensor, chains: Tensor, returns: Tensor, advantages: Tensor, old_log_probs: Tensor
    ) -> tuple[Tensor, Tensor, float, float]:
        cfg: DPPOConfig = self.config
        new_log_probs = self._log_probs(chains, obs)  # (B, k)
        if cfg.norm_adv:
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        adv = advantages[:, None] * self.denoising_discount[None, :]
        log_ratio = new_log_probs - old_log_probs
        ratio = log_ratio.exp()
        clip = self.clip_coef[None, :]
        pg_loss = torch.max(-adv * ratio, -adv * torch.clamp(ratio, 1 - clip, 1 + clip)).mean()
        v_loss = 0.5 * ((self.critic(obs) - returns) ** 2).mean()
        with torch.no_grad():
            approx_kl = float(((ratio - 1) - log_ratio).mean())
            clipfrac = float(((ratio - 1).abs() > clip).float().mean())
        return pg_loss, v_loss, approx_kl, clipfrac

    # --- checkpoint ------------------------------------------------------------------------
    def extra_state(self) -> dict[str, Any]:
        return {"reward_scaler": self.reward_scaler.state_dict()}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        self.reward_scaler.load_state_dict(state["reward_scaler"])
