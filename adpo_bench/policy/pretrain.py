"""Behaviour-cloning pre-training of the diffusion policy, with the reference's settings.

AdamW (taken from the optimizer registry like every other optimizer here), lr cosine-decayed
from ``lr`` to ``min_lr`` over the run, weight decay 1e-6, batch 128, and an EMA of the weights
(decay 0.995, updated every ``ema_every`` batches from ``ema_start`` on, as in the reference
from v0.7); the EMA weights are what gets saved.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm.auto import tqdm

from adpo_bench import registry
from adpo_bench.checkpoints.io import save_policy
from adpo_bench.datasets.minari_io import Transitions
from adpo_bench.policy.diffusion import DiffusionConfig, DiffusionPolicy
from adpo_bench.specs import TaskSpec
from adpo_bench.tasks.base import Normalization


@dataclass(frozen=True)
class PretrainConfig:
    n_updates: int = 20_000
    batch_size: int = 128
    lr: float = 1e-3
    min_lr: float = 1e-4
    weight_decay: float = 1e-6
    ema_decay: float = 0.995
    ema_start: int = 1_000
    ema_every: int = 10
    seed: int = 0
    denoising_steps: int = 20
    mlp_dims: tuple[int, ...] = (512, 512, 512)
    time_dim: int = 16
    activation: str = "relu"
    cond_mlp_dims: tuple[int, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)


def action_chunks(data: Transitions, horizon: int) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """(obs_t, a_{t:t+horizon}) for every t whose whole chunk lies inside its episode."""
    ends = np.cumsum(data.episode_lengths)
    starts = ends - data.episode_lengths
    index = np.concatenate([np.arange(s, e - horizon + 1) for s, e in zip(starts, ends, strict=True)])
    chunk_index = index[:, None] + np.arange(horizon)[None, :]
    return data.observations[index], data.actions[chunk_index]


def pretrain(
    task: TaskSpec,
    data: Transitions,
    output: str | Path,
    config: PretrainConfig = PretrainConfig(),
    *,
    provenance: dict[str, Any] | None = None,
    progress: bool = True,
) -> tuple[DiffusionPolicy, str]:
    """Pre-train a policy on ``data`` and save it to ``output``; returns (EMA policy, sha256)."""
    torch.manual_seed(config.seed)
    if task.normalize_from_data:
        normalization = Normalization.from_data(data.observations, data.actions)
    else:
        normalization = Normalization.identity(task.obs_dim, task.act_dim)
    obs, chunks = action_chunks(data, task.act_steps)
    obs_t = torch.from_numpy(normalization.normalize_obs(obs))
    act_t = torch.from_numpy(normalization.normalize_action(chunks))

    policy = DiffusionPolicy(
        DiffusionConfig(
            obs_dim=task.obs_dim,
            act_dim=task.act_dim,
            horizon=task.act_steps,
            denoising_steps=config.denoising_steps,
            mlp_dims=tuple(config.mlp_dims),
            time_dim=config.time_dim,
            activation=config.activation,
            cond_mlp_dims=tuple(config.cond_mlp_dims),
        )
    )
    make_optimizer = registry.optimizers.get("adamw")
    optimizer = make_optimizer(policy.network.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=config.n_updates, eta_min=config.min_lr)
    ema = AveragedModel(policy.network, multi_avg_fn=get_ema_multi_avg_fn(config.ema_decay))

    losses: list[float] = []
    bar = tqdm(range(config.n_updates), desc=f"pretrain {task.name}", disable=not progress, unit="upd")
    for update in bar:
        batch = torch.randint(0, len(obs_t), (config.batch_size,))
        loss = policy.denoising_loss(act_t[batch], obs_t[batch])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        schedule.step()
        if update >= config.ema_start and (update - config.ema_start) % config.ema_every == 0:
            ema.update_parameters(policy.network)
        losses.append(loss.item())
        if update % 200 == 0:
            bar.set_postfix(loss=f"{np.mean(losses[-200:]):.4f}")
    if ema.n_averaged.item() > 0:
        policy.network.load_state_dict(ema.module.state_dict())

    record = {
        "pretrain": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(config).items()},
        "dataset": data.metadata.get("dataset_id"),
        "dataset_sha256": data.metadata.get("manifest", {}).get("sha256"),
        "n_chunks": len(obs_t),
        "final_loss": float(np.mean(losses[-200:])),
        **(provenance or {}),
    }
    sha = save_policy(output, policy, normalization, record)
    return policy, sha


def config_for(task: TaskSpec, **overrides: Any) -> PretrainConfig:
    """The task's pre-training defaults (``TaskSpec.pretrain``) with ``overrides`` on top."""
    settings = {**task.pretrain, **overrides}
    for key in ("mlp_dims", "cond_mlp_dims"):
        if key in settings:
            settings[key] = tuple(settings[key])
    return PretrainConfig(**settings)
