"""The networks of the reference code: residual MLPs, the diffusion MLP and the critics."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn

ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "mish": nn.Mish, "elu": nn.ELU, "gelu": nn.GELU}


def activation(name: str) -> nn.Module:
    try:
        return ACTIVATIONS[name.lower()]()
    except KeyError:
        raise ValueError(f"unknown activation {name!r}; choose from {sorted(ACTIVATIONS)}") from None


class PreActivationResidualBlock(nn.Module):
    """x + L2(act(L1(act(x))))."""

    def __init__(self, dim: int, act: str) -> None:
        super().__init__()
        self.l1 = nn.Linear(dim, dim)
        self.l2 = nn.Linear(dim, dim)
        self.act = activation(act)

    def forward(self, x: Tensor) -> Tensor:
        return x + self.l2(self.act(self.l1(self.act(x))))


class ResidualMLP(nn.Module):
    """Linear(in, h) → (len(hidden) − 1)/2 residual blocks → Linear(h, out); hidden widths equal."""

    def __init__(self, in_dim: int, hidden: Sequence[int], out_dim: int, act: str = "mish") -> None:
        super().__init__()
        if len(set(hidden)) != 1 or len(hidden) % 2 == 0:
            raise ValueError(f"a residual MLP needs an odd number of equal hidden widths, got {list(hidden)}")
        width = hidden[0]
        blocks = [PreActivationResidualBlock(width, act) for _ in range((len(hidden) - 1) // 2)]
        self.net = nn.Sequential(nn.Linear(in_dim, width), *blocks, nn.Linear(width, out_dim))

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


class MLP(nn.Sequential):
    """Plain MLP: (Linear → act) per hidden width, then Linear(out)."""

    def __init__(self, in_dim: int, hidden: Sequence[int], out_dim: int, act: str = "mish") -> None:
        layers: list[nn.Module] = []
        for width in hidden:
            layers += [nn.Linear(in_dim, width), activation(act)]
            in_dim = width
        layers.append(nn.Linear(in_dim, out_dim))
        super().__init__(*layers)


class SinusoidalTimeEmbedding(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        half = dim // 2
        scale = math.log(10000) / (half - 1)
        self.freqs: Tensor
        self.register_buffer("freqs", torch.exp(torch.arange(half) * -scale), persistent=False)

    def forward(self, t: Tensor) -> Tensor:
        angles = t.float()[:, None] * self.freqs[None, :]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


def encoder(in_dim: int, widths: Sequence[int], act: str) -> nn.Sequential:
    """(Linear → act) per width, the last layer activated too (the reference's ``cond_mlp``)."""
    layers: list[nn.Module] = []
    for width in widths:
        layers += [nn.Linear(in_dim, width), activation(act)]
        in_dim = width
    return nn.Sequential(*layers)


class DiffusionMLP(nn.Module):
    """ε-network: input [flattened noisy chunk, time embedding, observation feature] → flattened ε.

    The observation feature is the observation itself, or with ``cond_mlp_dims`` its encoding by
    an activated MLP of those widths (the reference's square network: [512, 64]).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        horizon: int,
        mlp_dims: Sequence[int] = (512, 512, 512),
        time_dim: int = 16,
        act: str = "relu",
        residual: bool = True,
        cond_mlp_dims: Sequence[int] = (),
    ) -> None:
        super().__init__()
        self.obs_dim, self.act_dim, self.horizon = obs_dim, act_dim, horizon
        self.time_embedding = nn.Sequential(
            SinusoidalTimeEmbedding(time_dim),
            nn.Linear(time_dim, 2 * time_dim),
            nn.Mish(),
            nn.Linear(2 * time_dim, time_dim),
        )
        self.cond_encoder = encoder(obs_dim, cond_mlp_dims, act) if cond_mlp_dims else None
        cond_dim = cond_mlp_dims[-1] if cond_mlp_dims else obs_dim
        in_dim = act_dim * horizon + time_dim + cond_dim
        body = ResidualMLP if residual else MLP
        self.body = body(in_dim, mlp_dims, act_dim * horizon, act)

    def forward(self, x: Tensor, t: Tensor, obs: Tensor) -> Tensor:
        batch = x.shape[0]
        cond = obs.reshape(batch, -1)
        if self.cond_encoder is not None:
            cond = self.cond_encoder(cond)
        h = torch.cat([x.reshape(batch, -1), self.time_embedding(t), cond], dim=-1)
        return self.body(h).view(batch, self.horizon, self.act_dim)


class ValueCritic(nn.Module):
    """V(s): residual MLP [obs, 256, 256, 256, 1] with Mish (the reference's CriticObs)."""

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (256, 256, 256), act: str = "mish") -> None:
        super().__init__()
        self.net = ResidualMLP(obs_dim, hidden, 1, act)

    def forward(self, obs: Tensor) -> Tensor:
        return self.net(obs).squeeze(-1)


class DoubleQCritic(nn.Module):
    """Two Q(s, a-chunk) heads. Plain MLPs, as the reference's ``residual_tyle`` typo makes them."""

    def __init__(
        self, obs_dim: int, act_dim: int, horizon: int, hidden: Sequence[int] = (256, 256, 256), act: str = "mish"
    ) -> None:
        super().__init__()
        in_dim = obs_dim + act_dim * horizon
        self.q1 = MLP(in_dim, hidden, 1, act)
        self.q2 = MLP(in_dim, hidden, 1, act)

    def forward(self, obs: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
        x = torch.cat([obs.reshape(obs.shape[0], -1), actions.reshape(actions.shape[0], -1)], dim=-1)
        return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)
