"""The reference's initial noise and running reward scaler, each behind its switch."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch

from adpo_bench import registry
from adpo_bench.algorithms.common import RunningRewardScaler
from adpo_bench.algorithms.dppo import DPPO

from .helpers import make_algorithm

ALGORITHMS = ("dppo", "dipo", "idql", "dql", "qsm", "dawr")


def _initial_noise(reference: bool) -> torch.Tensor:
    algo = make_algorithm(
        DPPO, {"ft_denoising_steps": 20, "randn_clip_value": 0.5, "reference_initial_noise": reference}
    )
    torch.manual_seed(0)
    _, extras = algo.act(torch.zeros(64, 4), deterministic=False)
    return extras["chains"][:, 0]  # the chain's first entry is the input of step K - 1: x_K


def test_the_reference_leaves_the_chains_initial_noise_unclamped():
    clamped, unclamped = _initial_noise(False), _initial_noise(True)
    assert clamped.abs().max() <= 0.5 < unclamped.abs().max()
    assert torch.equal(unclamped.clamp(-0.5, 0.5), clamped)  # the same draw, only the clamp differs


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_every_algorithm_samples_with_the_switchs_initial_noise(algorithm: str, monkeypatch: pytest.MonkeyPatch):
    for reference in (False, True):
        algo = make_algorithm(registry.algorithms.get(algorithm), {"reference_initial_noise": reference})
        seen: list[bool] = []

        def spy(*args: Any, _sample: Any = algo.policy.sample, _seen: list[bool] = seen, **kwargs: Any) -> Any:
            _seen.append(kwargs["clip_initial"])
            return _sample(*args, **kwargs)

        monkeypatch.setattr(algo.policy, "sample", spy)
        algo.act(torch.zeros(2, 4), deterministic=False)
        assert seen and set(seen) == {not reference}, algorithm


def _reference_scaler(rewards: np.ndarray, firsts: np.ndarray, gamma: float = 0.99) -> tuple[np.ndarray, float]:
    """The reference's RunningRewardScaler on one (n_envs, T) block, by hand: discounted returns restarted
    where ``firsts``, one update of (mean 0, var 1, count 1e-4) with all of them, M2 / (count − 1)."""
    returns = np.zeros_like(rewards)
    previous = np.zeros(rewards.shape[0])
    for t in range(rewards.shape[1]):
        previous = returns[:, t] = rewards[:, t] + (1 - firsts[:, t]) * gamma * previous
    flat = returns.reshape(-1)
    count, n = 1e-4, flat.size
    delta = flat.mean()
    m2 = 1.0 * count + flat.var() * n + delta**2 * count * n / (count + n)
    var = m2 / (count + n - 1)
    return np.clip(rewards / np.sqrt(var + 1e-8), -10, 10), var


REWARDS = np.array([[1.0, 2.0, 0.5, 3.0], [0.0, -1.0, 4.0, 2.0]])  # (n_envs, T)
DONES = np.array([[False, True, False, False], [False, False, False, True]])


def _scaled(reference: bool) -> tuple[torch.Tensor, float]:
    scaler = RunningRewardScaler(2, reference=reference)
    scaled = scaler(torch.tensor(REWARDS.T), torch.tensor(DONES.T))
    return scaled.T, float(scaler.var)


def test_the_reference_reward_scaler_updates_once_per_block_with_the_count_less_one():
    firsts = np.concatenate([np.zeros((2, 1)), DONES[:, :-1]], axis=1)  # an env's first step after a done
    expected, var = _reference_scaler(REWARDS, firsts)
    scaled, reference_var = _scaled(True)
    assert reference_var == pytest.approx(var, rel=1e-12)
    assert np.allclose(scaled.numpy(), expected, rtol=1e-12)
    default, default_var = _scaled(False)
    # per step with the count as denominator: here 8 returns against a prior count of 1e-4
    assert default_var == pytest.approx(var * (8 + 1e-4 - 1) / (8 + 1e-4), rel=1e-9)
    assert not np.allclose(default.numpy(), expected, rtol=1e-6)


def test_dppo_scales_rewards_with_the_reference_scaler_under_its_switch():
    assert not make_algorithm(DPPO, {}).reward_scaler.reference
    assert make_algorithm(DPPO, {"reference_reward_scaler": True}).reward_scaler.reference
