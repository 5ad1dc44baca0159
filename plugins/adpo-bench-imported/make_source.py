"""Stand-in for a policy trained in another code base: a diffusion policy in the DPPO reference's layout.

This script plays "elsewhere". It trains, in plain torch and without adpo_bench's policy code, an
ε-network with the DPPO reference's module names (``network.time_embedding``, ``network.mlp_mean.layers``)
by DDPM behaviour cloning on demonstrations of adpo_bench's ``reach`` task, and saves what the reference
saves: ``source/state_reach.pt`` holding ``{"epoch", "model", "ema"}`` state dicts, and
``source/normalization.npz`` with ``obs_min/obs_max/action_min/action_max``. Reach's observations and
actions already lie in [-1, 1] and its env applies no normalisation, so its bounds are ±1.

    python plugins/adpo-bench-imported/make_source.py      # writes source/ (about 20 s on one core)

``adpo-bench checkpoint import`` then turns it into the project's policy file (README.md).
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import torch
from torch import nn

from adpo_bench.tasks import reach

HERE = Path(__file__).resolve().parent
WIDTH, TIME_DIM, STEPS, HORIZON = 64, 16, 20, 4
UPDATES, BATCH, LR, EMA = 3000, 128, 1e-3, 0.995


class SinusoidalPosEmb(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(torch.arange(half) * -(math.log(10000) / (half - 1)))
        angles = t.float()[:, None] * freqs[None, :]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


class TwoLayerPreActivationResNetLinear(nn.Module):
    def __init__(self, width: int) -> None:
        super().__init__()
        self.l1, self.l2 = nn.Linear(width, width), nn.Linear(width, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.l2(torch.relu(self.l1(torch.relu(x))))


class ResidualMLP(nn.Module):
    def __init__(self, dims: list[int]) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            [nn.Linear(dims[0], dims[1]), TwoLayerPreActivationResNetLinear(dims[1]), nn.Linear(dims[1], dims[-1])]
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.layers:
            x = layer(x)
        return x


class DiffusionMLP(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int) -> None:
        super().__init__()
        self.act_dim = act_dim
        self.time_embedding = nn.Sequential(
            SinusoidalPosEmb(TIME_DIM), nn.Linear(TIME_DIM, 2 * TIME_DIM), nn.Mish(), nn.Linear(2 * TIME_DIM, TIME_DIM)
        )
        self.mlp_mean = ResidualMLP([act_dim * HORIZON + TIME_DIM + obs_dim, WIDTH, WIDTH, WIDTH, act_dim * HORIZON])

    def forward(self, x: torch.Tensor, t: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        h = torch.cat([x.reshape(len(x), -1), self.time_embedding(t), obs], dim=-1)
        return self.mlp_mean(h).view(len(x), HORIZON, self.act_dim)


class DiffusionModel(nn.Module):
    """Holds the ε-network as ``network``, so that its state dict keys read ``network.…`` as the reference's."""

    def __init__(self, network: nn.Module) -> None:
        super().__init__()
        self.network = network


def alphas_cumprod(steps: int, s: float = 0.008) -> torch.Tensor:
    x = torch.linspace(0, steps + 1, steps + 1, dtype=torch.float64)
    curve = torch.cos(((x / (steps + 1)) + s) / (1 + s) * math.pi * 0.5) ** 2
    betas = (1 - (curve / curve[0])[1:] / (curve / curve[0])[:-1]).clamp(0, 0.999)
    return torch.cumprod(1 - betas, dim=0).float()


def demonstrations(n_episodes: int = 500, seed: int = 7) -> tuple[torch.Tensor, torch.Tensor]:
    """(observation, next 4 actions) pairs from reach's medium demonstrator."""
    rng = np.random.default_rng(seed)
    env = reach.ReachVectorEnv(n_episodes, seed=seed, act_steps=1)
    obs, _ = env.reset(seed=seed)
    speed, offset = reach.demonstrator_episode_params(n_episodes, rng)
    observations, actions = [], []
    for _ in range(reach.EPISODE_STEPS):
        action = reach.demonstrator(obs, speed, offset, rng)
        observations.append(obs)
        actions.append(action)
        obs, _, _, _, _ = env.step(action[:, None, :])
    o, a = np.stack(observations, 1), np.stack(actions, 1)  # (E, T, ·)
    starts = range(reach.EPISODE_STEPS - HORIZON + 1)
    chunks = np.stack([a[:, t : t + HORIZON] for t in starts], 1)
    return torch.from_numpy(o[:, : len(starts)].reshape(-1, 4)), torch.from_numpy(chunks.reshape(-1, HORIZON, 2))


def main() -> None:
    torch.manual_seed(0)
    obs, chunks = demonstrations()
    model = DiffusionModel(DiffusionMLP(obs.shape[1], chunks.shape[2]))
    ema = copy.deepcopy(model)
    optimizer = torch.optim.AdamW(model.parameters(), lr=LR, weight_decay=1e-6)
    ac = alphas_cumprod(STEPS)
    for update in range(UPDATES):
        idx = torch.randint(0, len(obs), (BATCH,))
        t = torch.randint(0, STEPS, (BATCH,))
        noise = torch.randn(BATCH, HORIZON, chunks.shape[2])
        a = ac[t].view(-1, 1, 1)
        noisy = a.sqrt() * chunks[idx] + (1 - a).sqrt() * noise
        loss = ((model.network(noisy, t, obs[idx]) - noise) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        with torch.no_grad():
            for e, p in zip(ema.parameters(), model.parameters(), strict=True):
                e.lerp_(p, 1 - EMA if update >= 500 else 1.0)
    (HERE / "source").mkdir(exist_ok=True)
    torch.save(
        {"epoch": UPDATES, "model": model.state_dict(), "ema": ema.state_dict()}, HERE / "source" / "state_reach.pt"
    )
    ones = np.ones
    np.savez(
        HERE / "source" / "normalization.npz",
        obs_min=-ones(4),
        obs_max=ones(4),
        action_min=-ones(2),
        action_max=ones(2),
    )
    print(f"source/state_reach.pt: final loss {loss.item():.4f}")


if __name__ == "__main__":
    main()
