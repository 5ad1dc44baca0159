"""The diffusion policy's DDPM math, its files, pre-training, and the shipped reach checkpoint."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from adpo_bench import registry
from adpo_bench.checkpoints.io import CheckpointError, check_fits, load_checkpoint, read_policy_file, save_policy
from adpo_bench.datasets.minari_io import load_transitions
from adpo_bench.datasets.reach_demos import DATASET_ID, make_reach_medium
from adpo_bench.fileio import file_sha256
from adpo_bench.policy.diffusion import DiffusionConfig, DiffusionPolicy, cosine_beta_schedule
from adpo_bench.policy.pretrain import PretrainConfig, action_chunks, pretrain
from adpo_bench.tasks.base import Normalization


class FixedNoise(nn.Module):
    """An ε-network that always predicts ``eps``."""

    def __init__(self, eps: torch.Tensor) -> None:
        super().__init__()
        self.eps = eps

    def forward(self, x, t, obs):
        return self.eps.expand_as(x)


def small_policy(steps: int = 5) -> DiffusionPolicy:
    return DiffusionPolicy(DiffusionConfig(obs_dim=3, act_dim=2, horizon=4, denoising_steps=steps, mlp_dims=(32,) * 3))


def test_cosine_schedule_by_hand():
    betas = cosine_beta_schedule(2)
    f = [math.cos((i / 2 + 0.008) / 1.008 * math.pi / 2) ** 2 for i in range(3)]  # ᾱ(i/T), T = 2
    expected = [1 - f[1] / f[0], min(1 - f[2] / f[1], 0.999)]  # the last beta is 1 before the clip
    assert betas.tolist() == pytest.approx(expected, rel=1e-6)
    long = cosine_beta_schedule(20)
    assert float(long.max()) == pytest.approx(0.999) and float(long.min()) > 0 and torch.all(long[1:] >= long[:-1])


def test_reverse_step_with_the_true_noise_recovers_the_posterior_mean():
    policy = small_policy()
    x0 = torch.rand(1, 4, 2) * 1.6 - 0.8
    eps = torch.randn(1, 4, 2)
    t = torch.tensor([3])
    x_t = policy.q_sample(x0, t, eps)
    mean, std = policy.p_mean_std(x_t, t, torch.zeros(1, 3), FixedNoise(eps))
    ac = torch.cumprod(1 - policy.betas, 0)
    a_t, ac_t, ac_prev = 1 - policy.betas[3], ac[3], ac[2]
    expected = (policy.betas[3] * ac_prev.sqrt() * x0 + (1 - ac_prev) * a_t.sqrt() * x_t) / (1 - ac_t)
    torch.testing.assert_close(mean, expected, rtol=1e-5, atol=1e-6)
    assert std[0, 0, 0].item() == pytest.approx(math.sqrt(policy.betas[3] * (1 - ac_prev) / (1 - ac_t)), rel=1e-5)


def test_x0_estimate_is_clamped():
    policy = small_policy()
    x_t = torch.full((1, 4, 2), 50.0)
    mean, _ = policy.p_mean_std(x_t, torch.tensor([0]), torch.zeros(1, 3), FixedNoise(torch.zeros(1, 4, 2)))
    # at t = 0 the mean is the clamped x0 estimate itself (coefficient of x_t is 0)
    torch.testing.assert_close(mean, torch.ones(1, 4, 2))


def test_chain_log_prob_matches_a_gaussian_by_hand():
    torch.manual_seed(0)
    policy = small_policy()
    obs = torch.randn(6, 3)
    actions, chain = policy.sample(obs, min_std=0.1, record_last=3)
    assert chain.shape == (6, 4, 4, 2) and torch.equal(actions, chain[:, -1].clamp(-1, 1))
    log_probs = policy.chain_log_prob(chain, obs, policy.network, min_std=0.1)
    assert log_probs.shape == (6, 3)
    # step i = 1 of the recorded chain is denoising step t = 1
    mean, std = policy.p_mean_std(chain[:, 1], torch.full((6,), 1), obs, policy.network)
    std = std.clamp(min=0.1)
    by_hand = torch.distributions.Normal(mean, std).log_prob(chain[:, 2]).clamp(-5, 2).mean(dim=(1, 2))
    torch.testing.assert_close(log_probs[:, 1], by_hand, rtol=1e-5, atol=1e-5)


def test_deterministic_sampling_adds_no_noise_at_the_last_step():
    policy = small_policy(steps=1)  # a single denoising step: t = 0
    policy.network = FixedNoise(torch.zeros(1, 4, 2))
    obs = torch.zeros(3, 3)
    torch.manual_seed(1)
    x_start = torch.randn(3, 4, 2).clamp(-3.0, 3.0)
    mean, _ = policy.p_mean_std(x_start, torch.zeros(3, dtype=torch.long), obs, policy.network)
    torch.manual_seed(1)
    deterministic, _ = policy.sample(obs, deterministic=True)
    torch.manual_seed(1)
    explored, _ = policy.sample(obs, deterministic=False, min_std=0.1)
    torch.testing.assert_close(deterministic, mean.clamp(-1, 1))
    assert not torch.allclose(explored, mean.clamp(-1, 1))


def test_policy_file_round_trip_and_refusals(tmp_path: Path):
    policy = small_policy()
    norm = Normalization.identity(3, 2)
    path = tmp_path / "p.safetensors"
    sha = save_policy(path, policy, norm, {"made_by": "test"})
    assert sha == file_sha256(path)
    loaded, loaded_norm, provenance = read_policy_file(path)
    assert provenance == {"made_by": "test"} and loaded.config == policy.config
    for a, b in zip(policy.network.state_dict().values(), loaded.network.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    np.testing.assert_array_equal(loaded_norm.obs_max, norm.obs_max)
    with pytest.raises(CheckpointError, match="needs"):
        check_fits("p", loaded.config, registry.tasks.get("reach"))
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(CheckpointError, match="unreadable"):
        read_policy_file(path)


def test_the_same_policy_gives_the_same_file_in_every_process(tmp_path: Path):
    """safetensors orders its header by a per-process hash map; the project's files sort it."""
    code = (
        "import sys, torch; torch.manual_seed(0);"
        "from adpo_bench.checkpoints.io import save_policy; from adpo_bench.policy.diffusion import "
        "DiffusionConfig, DiffusionPolicy; from adpo_bench.tasks.base import Normalization;"
        "p = DiffusionPolicy(DiffusionConfig(obs_dim=3, act_dim=2, horizon=4, mlp_dims=(8, 8, 8), time_dim=4));"
        "print(save_policy(sys.argv[1], p, Normalization.identity(3, 2), {'a': 1, 'b': [2], 'c': 'x'}))"
    )
    shas = [
        subprocess.run(
            [sys.executable, "-c", code, str(tmp_path / f"{i}.safetensors")], capture_output=True, text=True, check=True
        ).stdout.strip()
        for i in range(3)
    ]
    assert len(set(shas)) == 1 and len(shas[0]) == 64
    read_policy_file(tmp_path / "0.safetensors")


def test_action_chunks_stay_inside_episodes(tmp_path: Path):
    make_reach_medium(tmp_path, n_episodes=3)
    data = load_transitions(DATASET_ID, root=tmp_path)
    obs, chunks = action_chunks(data, 4)
    assert obs.shape == (3 * 37, 4) and chunks.shape == (3 * 37, 4, 2)
    np.testing.assert_array_equal(chunks[37, 0], data.actions[40])  # second episode starts at 40


def test_pretraining_lowers_the_loss_and_saves_a_loadable_policy(tmp_path: Path):
    make_reach_medium(tmp_path, n_episodes=50)
    data = load_transitions(DATASET_ID, root=tmp_path)
    task = registry.tasks.get("reach")
    config = PretrainConfig(n_updates=300, mlp_dims=(64, 64, 64), ema_start=100, ema_every=5)
    policy, sha = pretrain(task, data, tmp_path / "bc.safetensors", config, progress=False)
    obs, chunks = action_chunks(data, 4)
    fresh = DiffusionPolicy(policy.config)
    torch.manual_seed(0)
    trained_loss = policy.denoising_loss(torch.from_numpy(chunks), torch.from_numpy(obs)).item()
    torch.manual_seed(0)
    fresh_loss = fresh.denoising_loss(torch.from_numpy(chunks), torch.from_numpy(obs)).item()
    assert trained_loss < 0.7 * fresh_loss
    loaded, _, provenance = read_policy_file(tmp_path / "bc.safetensors")
    assert provenance["dataset"] == DATASET_ID and provenance["dataset_sha256"] == data.metadata["manifest"]["sha256"]


def test_shipped_reach_checkpoint_is_medium():
    task = registry.tasks.get("reach")
    spec = registry.checkpoints.get(task.default_checkpoint)
    assert file_sha256(spec.path) == spec.sha256
    policy, norm = load_checkpoint(spec, task)
    env = task.make_env(128, 0, norm)
    obs, _ = env.reset(seed=0)
    total = np.zeros(128)
    torch.manual_seed(0)
    with torch.no_grad():
        for _ in range(task.max_episode_steps // task.act_steps):
            actions, _ = policy.sample(torch.from_numpy(obs), deterministic=True)
            obs, reward, _, _, info = env.step(actions.numpy())
            total += reward
    score = task.normalized_score(float(total.mean()))
    assert 0.4 < score < 0.8, score  # clearly better than random, clearly short of optimal


def _sample_by_tensors(policy: DiffusionPolicy, obs: torch.Tensor, deterministic: bool) -> torch.Tensor:
    """The reverse chain written with p_mean_std's per-row (B, 1, 1) schedule tensors."""
    x = torch.randn(obs.shape[0], policy.config.horizon, policy.config.act_dim).clamp_(-3.0, 3.0)
    for t in range(policy.denoising_steps - 1, -1, -1):
        mean, std = policy.p_mean_std(x, torch.full((obs.shape[0],), t), obs)
        if deterministic:
            std = torch.zeros_like(std) if t == 0 else std.clamp(min=1e-3)
        else:
            std = std.clamp(min=0.1)
        x = mean + std * torch.randn_like(x).clamp_(-3.0, 3.0)
    return x.clamp(-1.0, 1.0)


@pytest.mark.parametrize("deterministic", [False, True])
def test_sampling_with_scalar_schedule_entries_is_the_per_row_arithmetic_to_the_bit(deterministic: bool):
    torch.manual_seed(0)
    policy = small_policy(steps=8)
    obs = torch.randn(16, 3)
    with torch.no_grad():
        torch.manual_seed(1)
        sampled, _ = policy.sample(obs, deterministic=deterministic)
        torch.manual_seed(1)
        reference = _sample_by_tensors(policy, obs, deterministic)
    assert torch.equal(sampled, reference)
