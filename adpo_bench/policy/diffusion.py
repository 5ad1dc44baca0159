"""DDPM diffusion policy over action chunks, with the reference code's settings.

Cosine β schedule (s = 0.008, β ≤ 0.999), ε-prediction, K denoising steps, the x₀ estimate
clamped to ±``denoised_clip``, sampled noise clamped to ±``randn_clip``, and per-step standard
deviations clipped from below while exploring.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from adpo_bench.policy.networks import DiffusionMLP

DETERMINISTIC_MIN_STD = 1e-3
SAMPLING_SCHEDULE = (
    "sqrt_recip_alphas_cumprod",
    "sqrt_recipm1_alphas_cumprod",
    "mu_coef_x0",
    "mu_coef_xt",
    "posterior_std",
)


@dataclass(frozen=True)
class DiffusionConfig:
    obs_dim: int
    act_dim: int
    horizon: int
    denoising_steps: int = 20
    mlp_dims: tuple[int, ...] = (512, 512, 512)
    time_dim: int = 16
    activation: str = "relu"
    residual: bool = True
    denoised_clip: float = 1.0
    cond_mlp_dims: tuple[int, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["mlp_dims"] = list(self.mlp_dims)
        out["cond_mlp_dims"] = list(self.cond_mlp_dims)
        return out

    @staticmethod
    def from_dict(data: dict[str, Any]) -> DiffusionConfig:
        data = dict(data)
        data["mlp_dims"] = tuple(data["mlp_dims"])
        data["cond_mlp_dims"] = tuple(data.get("cond_mlp_dims", ()))
        return DiffusionConfig(**data)


def cosine_beta_schedule(steps: int, s: float = 0.008) -> Tensor:
    x = torch.linspace(0, steps + 1, steps + 1, dtype=torch.float64)
    alphas_cumprod = torch.cos(((x / (steps + 1)) + s) / (1 + s) * math.pi * 0.5) ** 2
    alphas_cumprod = alphas_cumprod / alphas_cumprod[0]
    betas = 1 - alphas_cumprod[1:] / alphas_cumprod[:-1]
    return betas.clamp(0.0, 0.999).float()


NetworkForStep = Callable[[int], nn.Module]


class DiffusionPolicy(nn.Module):
    """An ε-network plus the DDPM schedule; ``sample`` draws action chunks for observations."""

    def __init__(self, config: DiffusionConfig) -> None:
        super().__init__()
        self.config = config
        self.network = DiffusionMLP(
            config.obs_dim,
            config.act_dim,
            config.horizon,
            config.mlp_dims,
            config.time_dim,
            config.activation,
            config.residual,
            config.cond_mlp_dims,
        )
        betas = cosine_beta_schedule(config.denoising_steps)
        alphas = 1.0 - betas
        ac = torch.cumprod(alphas, dim=0)
        ac_prev = torch.cat([torch.ones(1), ac[:-1]])
        posterior_var = betas * (1.0 - ac_prev) / (1.0 - ac)
        buffers = {
            "betas": betas,
            "sqrt_alphas_cumprod": ac.sqrt(),
            "sqrt_one_minus_alphas_cumprod": (1.0 - ac).sqrt(),
            "sqrt_recip_alphas_cumprod": (1.0 / ac).sqrt(),
            "sqrt_recipm1_alphas_cumprod": (1.0 / ac - 1.0).sqrt(),
            "posterior_std": (0.5 * posterior_var.clamp(min=1e-20).log()).exp(),
            "mu_coef_x0": betas * ac_prev.sqrt() / (1.0 - ac),
            "mu_coef_xt": (1.0 - ac_prev) * alphas.sqrt() / (1.0 - ac),
        }
        for name, value in buffers.items():
            self.register_buffer(name, value, persistent=False)

    @property
    def denoising_steps(self) -> int:
        return self.config.denoising_steps

    def _coef(self, name: str, t: Tensor) -> Tensor:
        return getattr(self, name)[t].view(-1, 1, 1)

    def _posterior_mean(self, x: Tensor, eps: Tensor, coef: Callable[[str], Tensor | float]) -> Tensor:
        x0 = coef("sqrt_recip_alphas_cumprod") * x - coef("sqrt_recipm1_alphas_cumprod") * eps
        x0 = x0.clamp(-self.config.denoised_clip, self.config.denoised_clip)
        return coef("mu_coef_x0") * x0 + coef("mu_coef_xt") * x

    def p_mean_std(self, x: Tensor, t: Tensor, obs: Tensor, network: nn.Module | None = None) -> tuple[Tensor, Tensor]:
        """Mean of p(x_{t−1} | x_t) and the posterior std (unclipped), both (B, horizon, act_dim)."""
        eps = (network or self.network)(x, t, obs)
        mean = self._posterior_mean(x, eps, lambda name: self._coef(name, t))
        return mean, self._coef("posterior_std", t).expand_as(mean)

    def q_sample(self, x0: Tensor, t: Tensor, noise: Tensor) -> Tensor:
        return self._coef("sqrt_alphas_cumprod", t) * x0 + self._coef("sqrt_one_minus_alphas_cumprod", t) * noise

    def denoising_loss(self, actions: Tensor, obs: Tensor, reduction: str = "mean") -> Tensor:
        """The pre-training loss ‖ε − ε_θ(x_t, t, s)‖², t ~ U{0..K−1}; per sample with reduction="none"."""
        t = torch.randint(0, self.denoising_steps, (actions.shape[0],), device=actions.device)
        noise = torch.randn_like(actions)
        pred = self.network(self.q_sample(actions, t, noise), t, obs)
        per_sample = F.mse_loss(pred, noise, reduction="none").mean(dim=(1, 2))
        return per_sample.mean() if reduction == "mean" else per_sample

    def sample(
        self,
        obs: Tensor,
        *,
        deterministic: bool = False,
        min_std: float = 0.1,
        randn_clip: float = 3.0,
        network_for_step: NetworkForStep | None = None,
        record_last: int = 0,
        clip: bool = True,
        clip_initial: bool = True,
    ) -> tuple[Tensor, Tensor | None]:
        """Run the reverse chain; returns (actions, chain or None), the actions clamped to [-1, 1]
        unless ``clip`` is False (the clamp zeroes the gradient of a differentiable sample out of range).

        ``record_last = k`` records the last k steps' latents: a (B, k + 1, horizon, act_dim)
        chain whose entry i is the input of step t = k − 1 − i and entry k the final x₀.
        ``deterministic`` follows the reference's evaluation sampling: std clipped at 1e-3 and
        no noise at t = 0. ``clip_initial = False`` leaves the chain's initial noise x_K unclamped, as the
        reference does (its later steps' noise it clamps too).
        """
        batch = obs.shape[0]
        shape = (batch, self.config.horizon, self.config.act_dim)
        x = torch.randn(shape, device=obs.device)
        if clip_initial:
            x.clamp_(-randn_clip, randn_clip)
        chain: list[Tensor] | None = [] if record_last else None
        # Every row shares one t per step, so the schedule enters as Python scalars (the buffers' own
        # values) instead of gathered (B, 1, 1) tensors: fewer ops per step, the same arithmetic.
        schedule = {name: getattr(self, name).tolist() for name in SAMPLING_SCHEDULE}
        for t in range(self.denoising_steps - 1, -1, -1):
            if chain is not None and t < record_last:
                chain.append(x)
            network = network_for_step(t) if network_for_step is not None else self.network
            t_batch = torch.full((batch,), t, device=obs.device, dtype=torch.long)
            eps = network(x, t_batch, obs)
            at_t = {name: values[t] for name, values in schedule.items()}
            mean = self._posterior_mean(x, eps, at_t.__getitem__)
            std = at_t["posterior_std"]
            if deterministic:
                std = 0.0 if t == 0 else max(std, DETERMINISTIC_MIN_STD)
            else:
                std = max(std, min_std)
            noise = torch.randn_like(x).clamp_(-randn_clip, randn_clip)
            x = mean + std * noise
        if chain is not None:
            chain.append(x)
        actions = x.clamp(-1.0, 1.0) if clip else x
        return actions, (torch.stack(chain, dim=1) if chain is not None else None)

    def chain_log_prob(
        self,
        chain: Tensor,
        obs: Tensor,
        network: nn.Module,
        *,
        min_std: float = 0.1,
        clamp: tuple[float, float] = (-5.0, 2.0),
    ) -> Tensor:
        """Per-step log-probabilities of a recorded chain (B, k + 1, …) → (B, k).

        Each step's Gaussian log-density, with std clipped at ``min_std``, is clamped per
        dimension and averaged over (horizon, act_dim), as the reference's DPPO does.
        """
        batch, k1 = chain.shape[0], chain.shape[1]
        steps = k1 - 1
        x_t = chain[:, :-1].reshape(batch * steps, *chain.shape[2:])
        x_prev = chain[:, 1:].reshape(batch * steps, *chain.shape[2:])
        t = torch.arange(steps - 1, -1, -1, device=chain.device).repeat(batch)
        mean, std = self.p_mean_std(x_t, t, obs.repeat_interleave(steps, dim=0), network)
        std = std.clamp(min=min_std)
        log_prob = -((x_prev - mean) ** 2) / (2 * std**2) - std.log() - 0.5 * math.log(2 * math.pi)
        return log_prob.clamp(*clamp).mean(dim=(1, 2)).view(batch, steps)
