"""DAWR: advantage-weighted regression for a diffusion policy (reference v0.5, §5.4).

A replay buffer keeps the last ``buffer_size`` vector steps in time order. Each update computes
TD(λ) targets for the whole buffer with the current V critic, fits V to them, recomputes the
targets with the fitted V, and fine-tunes the whole denoiser with the per-sample denoising loss
weighted by clamp(exp(β·Â), max_adv_weight), Â = TD(λ) − V normalised per minibatch.

TD(λ) follows the reference's ``td_values``: target = V + α·Σₖ(γλ)ᵏδₜ₊ₖ with α = ``td_alpha``
(0.95), but with the task's γ (the reference hard-codes 0.99), bootstrapping from V of the true
successor and cutting the trace wherever the next buffered row does not continue the episode
(a truncation, or the harness's reset between iterations).

V regresses each state on its own target. Switches reproduce the reference's critic:
``reference_critic_loss`` its loss, which broadcasts a (B, 1) output against (B,) targets into the
mean over all B×B (state, target) pairs; ``reference_critic_sampling`` its minibatch indices;
``reference_td_bootstrap`` its TD(λ) successors (``gamma = 0.99`` its discount).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from adpo_bench.algorithms.base import AlgorithmContext, added_switch
from adpo_bench.algorithms.common import batched, gae, grad_steps_per_iteration, gradient_step, mean_metrics
from adpo_bench.algorithms.replay import ReplayAlgorithm, ReplayBuffer
from adpo_bench.policy.networks import ValueCritic


@dataclass(frozen=True)
class DAWRConfig:
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    gamma: float | None = None
    td_lambda: float = 0.95
    td_alpha: float = 0.95
    batch_size: int = 1000
    replay_ratio: float = 64
    critic_update_ratio: int = 4
    buffer_size: int = 5000
    beta: float = 10.0
    max_adv_weight: float = 100.0
    scale_reward_factor: float = 0.01
    n_critic_warmup_itr: int = 0
    min_sampling_denoising_std: float = 0.1
    randn_clip_value: float = 3.0
    max_grad_norm: float | None = None
    critic_dims: tuple[int, ...] = (256, 256, 256)
    # True reproduces the reference's initial noise x_K ~ N(0, I), not clamped to ±randn_clip_value as
    # the project's is (every later step's noise is clamped in both).
    reference_initial_noise: bool = added_switch()
    # True reproduces the reference's critic minibatches, drawn from the oldest 1/n_envs of the buffer.
    reference_critic_sampling: bool = False
    # True reproduces the reference's critic loss, mean((V(s) - td)**2) of a (B, 1) output against (B,)
    # targets, which broadcasts to every (state, target) pair of the minibatch.
    reference_critic_loss: bool = False
    # True reproduces the reference's TD(λ) successors: the next buffered row (so a truncation bootstraps
    # from the next episode's first state), the trace cut only by terminations, and the buffer's last row
    # bootstrapped from V of its own state.
    reference_td_bootstrap: bool = False
    value_batch_size: int = 10_000


def td_lambda_targets(
    rewards: Tensor,
    values: Tensor,
    next_values: Tensor,
    terminated: Tensor,
    cut: Tensor,
    gamma: float,
    lam: float,
    alpha: float,
) -> Tensor:
    """V + α·GAE(γ, λ) over a (T, n_envs) block; ``cut`` ends the trace but still bootstraps."""
    return values + alpha * gae(rewards, values, next_values, terminated, cut, gamma, lam)


def reference_td_successors(values: Tensor, terminated: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """(next values, terminated, cut) as the reference's ``td_values`` reads a (T, n_envs) buffer:
    every row's successor is the next buffered row, whatever episode it belongs to, only a
    termination stops the trace, and the last row, which has no next row, bootstraps from V of its
    own state (its ``next_value`` starts as ``state_values[-1]``)."""
    next_values = torch.cat([values[1:], values[-1:]])
    return next_values, terminated, torch.zeros_like(terminated)


def value_loss(values: Tensor, targets: Tensor) -> Tensor:
    return ((values - targets) ** 2).mean()


def all_pairs_value_loss(values: Tensor, targets: Tensor) -> Tensor:
    """The reference's broadcast loss: the mean of (V_i − td_j)² over all B×B pairs (i, j).

    It equals mean((V − mean(td))²) + var(td), so it regresses every state's value towards the
    minibatch's mean target.
    """
    return ((values[:, None] - targets[None, :]) ** 2).mean()


def normalize(x: Tensor, eps: float = 1e-6) -> Tensor:
    return (x - x.mean()) / (x.std() + eps)


def awr_weights(advantages: Tensor, beta: float, max_weight: float) -> Tensor:
    """clamp(exp(β·A), max=max_weight)."""
    return torch.exp(beta * advantages).clamp(max=max_weight)


def awr_actor_loss(per_sample_loss: Tensor, weights: Tensor) -> Tensor:
    return (per_sample_loss * weights).mean()


class DAWR(ReplayAlgorithm):
    name = "dawr"
    version = 1
    roles = ("actor", "critic")
    Config = DAWRConfig

    def __init__(self, ctx: AlgorithmContext) -> None:
        super().__init__(ctx)
        cfg: DAWRConfig = self.config
        self.policy = ctx.policy.to(self.device)
        self.policy.network.requires_grad_(True)
        self.critic = ValueCritic(ctx.task.obs_dim, cfg.critic_dims).to(self.device)
        self.networks = {"actor": self.policy.network, "critic": self.critic}
        self.actor_optimizer = self.optimizer("actor", self.policy.network.parameters(), cfg.actor_lr)
        self.critic_optimizer = self.optimizer("critic", self.critic.parameters(), cfg.critic_lr)
        self.buffer = ReplayBuffer(
            cfg.buffer_size,
            ctx.n_envs,
            ctx.task.obs_dim,
            (ctx.task.act_steps, ctx.task.act_dim),
            self.device,
            reward_scale=cfg.scale_reward_factor,
        )
        self.gamma = ctx.gamma
        self.n_grad_steps = grad_steps_per_iteration(ctx.n_steps, ctx.n_envs, cfg.batch_size, cfg.replay_ratio)
        self.n_critic_steps = max(1, self.n_grad_steps // cfg.critic_update_ratio)

    # --- rollout ---------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs: Tensor, *, deterministic: bool) -> tuple[Tensor, dict[str, Tensor]]:
        cfg: DAWRConfig = self.config
        actions, _ = self.policy.sample(
            obs,
            deterministic=deterministic,
            min_std=cfg.min_sampling_denoising_std,
            randn_clip=cfg.randn_clip_value,
            clip_initial=not cfg.reference_initial_noise,
        )
        return actions, {}

    # --- update ----------------------------------------------------------------------------
    def _td_targets(self, data: dict[str, Tensor], cut: Tensor) -> tuple[Tensor, Tensor]:
        """(values, TD(λ) targets), each (T, n_envs), with the critic as it is now."""
        cfg: DAWRConfig = self.config
        T, n = data["reward"].shape
        bs = cfg.value_batch_size
        values = batched(self.critic, data["obs"].reshape(T * n, -1), batch_size=bs).view(T, n)
        terminated = data["terminated"]
        if cfg.reference_td_bootstrap:
            next_values, terminated, cut = reference_td_successors(values, terminated)
        else:
            next_values = batched(self.critic, data["next_obs"].reshape(T * n, -1), batch_size=bs).view(T, n)
        targets = td_lambda_targets(
            data["reward"], values, next_values, terminated, cut, self.gamma, cfg.td_lambda, cfg.td_alpha
        )
        return values, targets

    @staticmethod
    def _episode_cuts(data: dict[str, Tensor]) -> Tensor:
        """Where row t + 1 of an env is not the successor of row t (truncation, reset, buffer end)."""
        cut = data["truncated"].clone()
        continues = (data["next_obs"][:-1] == data["obs"][1:]).all(dim=-1)
        cut[:-1] |= ~continues
        cut[-1] = True
        return cut

    def _critic_indices(self, n_rows: int, total: int) -> Tensor:
        cfg: DAWRConfig = self.config
        high = n_rows if cfg.reference_critic_sampling else total
        return torch.randint(0, high, (cfg.batch_size,), device=self.device)

    def update(self, iteration: int) -> dict[str, float]:
        cfg: DAWRConfig = self.config
        data = self.buffer.ordered()
        T, n = data["reward"].shape
        total = T * n
        obs = data["obs"].reshape(total, -1)
        actions = data["actions"].reshape(total, *data["actions"].shape[2:])
        cut = self._episode_cuts(data)

        _, targets = self._td_targets(data, cut)
        flat_targets = targets.reshape(total)
        critic_losses: list[Tensor] = []
        critic_loss = all_pairs_value_loss if cfg.reference_critic_loss else value_loss
        for _ in range(self.n_critic_steps):
            idx = self._critic_indices(T, total)
            loss = critic_loss(self.critic(obs[idx]), flat_targets[idx])
            critic_losses.append(gradient_step(self.critic_optimizer, loss))

        values, targets = self._td_targets(data, cut)
        advantages = (targets - values).reshape(total)
        actor_losses: list[Tensor] = []
        mean_weights: list[Tensor] = []
        clamped: list[Tensor] = []
        if iteration >= cfg.n_critic_warmup_itr:
            for _ in range(self.n_grad_steps):
                idx = torch.randint(0, total, (cfg.batch_size,), device=self.device)
                weights = awr_weights(normalize(advantages[idx]), cfg.beta, cfg.max_adv_weight)
                per_sample = self.policy.denoising_loss(actions[idx], obs[idx], reduction="none")
                loss = awr_actor_loss(per_sample, weights)
                actor_losses.append(gradient_step(self.actor_optimizer, loss, self.policy.network, cfg.max_grad_norm))
                mean_weights.append(weights.mean())
                clamped.append((weights >= cfg.max_adv_weight).float().mean())

        out = {
            "td_target_mean": float(targets.mean()),
            "grad_steps": float(len(actor_losses)),
            "critic_grad_steps": float(len(critic_losses)),
            "buffer_steps": float(T),
        }
        return out | mean_metrics(
            {
                "critic_loss": critic_losses,
                "actor_loss": actor_losses,
                "awr_weight_mean": mean_weights,
                "awr_clamped_frac": clamped,
            }
        )
