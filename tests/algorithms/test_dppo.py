"""DPPO: the clip schedule, the denoising discount, the clipped surrogate, the target-KL stop, the critic
warm-up, the running reward scaler and GAE at truncations, each against a hand-computed case."""

from __future__ import annotations

import math
from typing import Any

import pytest
import torch

from adpo_bench.algorithms import dppo
from adpo_bench.algorithms.base import Transition
from adpo_bench.algorithms.common import RunningRewardScaler, gae, reference_next_values
from adpo_bench.algorithms.dppo import DPPO

from .helpers import make_algorithm, record_calls, snapshot, unchanged

# reach: 4-dim observations, chunks of 4 two-dim actions
SMALL = {"critic_dims": [16, 16, 16], "ft_denoising_steps": 4}


def dppo_rollout(algo: DPPO, n_steps: int, n_envs: int = 4, truncate_at: int | None = None) -> None:
    """``n_steps`` vector steps with the policy's own chains; the episodes of every env are truncated
    after step ``truncate_at`` (the next step starts a fresh one)."""
    obs = torch.rand(n_envs, 4) * 2 - 1
    for t in range(n_steps):
        actions, extras = algo.act(obs, deterministic=False)
        next_obs = torch.rand(n_envs, 4) * 2 - 1
        truncated = torch.full((n_envs,), t == truncate_at)
        reward = -torch.rand(n_envs)
        algo.observe(
            Transition(obs, actions, reward, torch.zeros(n_envs, dtype=torch.bool), truncated, next_obs, extras)
        )
        obs = torch.rand(n_envs, 4) * 2 - 1 if t == truncate_at else next_obs


# --- the schedules ---------------------------------------------------------------------------------
def test_clip_schedule_rises_exponentially_from_the_base_at_the_noisiest_step():
    algo = make_algorithm(
        DPPO, {**SMALL, "clip_ploss_coef": 0.01, "clip_ploss_coef_base": 0.001, "clip_ploss_coef_rate": 3.0}
    )
    # eps_i = 0.001 + 0.009·(exp(3·i/3) − 1)/(exp(3) − 1), i = 0..3; e³ − 1 = 19.0855
    # i = 1: (e − 1) / 19.0855 = 0.090031 → 0.0018103; i = 2: (e² − 1) / 19.0855 = 0.334759 → 0.0040128
    expected = torch.tensor([0.001, 0.0018103, 0.0040128, 0.01])
    assert torch.allclose(algo.clip_coef, expected, atol=1e-7)
    gym = make_algorithm(DPPO, {**SMALL, "clip_ploss_coef": 0.01, "clip_ploss_coef_base": 0.01})
    assert torch.allclose(gym.clip_coef, torch.full((4,), 0.01))  # the gym configs: a constant 0.01
    one = make_algorithm(DPPO, {**SMALL, "ft_denoising_steps": 1, "clip_ploss_coef_base": 0.001})
    assert one.clip_coef.tolist() == pytest.approx([0.01])  # a single fine-tuned step gets the final clip


def test_denoising_discount_weights_the_final_step_one():
    algo = make_algorithm(DPPO, {**SMALL, "ft_denoising_steps": 3, "gamma_denoising": 0.5})
    assert algo.denoising_discount.tolist() == [0.25, 0.5, 1.0]  # γ^(K' − i − 1), i = 0 the noisiest


# --- the loss --------------------------------------------------------------------------------------
def test_surrogate_discounts_and_clips_each_denoising_step_by_hand():
    params = {
        **SMALL,
        "ft_denoising_steps": 3,
        "gamma_denoising": 0.5,
        "clip_ploss_coef": 0.2,
        "clip_ploss_coef_base": 0.1,
        "norm_adv": False,
    }
    algo = make_algorithm(DPPO, params)
    clip = algo.clip_coef  # 0.1, 0.1 + 0.1·(e^1.5 − 1)/(e³ − 1), 0.2
    obs = torch.rand(2, 4) * 2 - 1
    _, extras = algo.act(obs, deterministic=False)
    chains = extras["chains"]
    with torch.no_grad():
        new = algo._log_probs(chains, obs)
    old = new - math.log(1.5)  # ratio 1.5 at every step, outside every clip range
    advantages = torch.tensor([2.0, -1.0])
    returns = torch.tensor([0.5, -0.5])
    pg_loss, v_loss, approx_kl, clipfrac = algo._loss(obs, chains, returns, advantages, old)
    # A > 0: max(−A·1.5, −A·(1 + eps_i)) = −A·(1 + eps_i); A < 0: −A·1.5, unclipped
    discount = torch.tensor([0.25, 0.5, 1.0])
    first = -2.0 * discount * (1 + clip)
    second = 1.0 * discount * 1.5
    assert pg_loss.item() == pytest.approx(float(torch.cat([first, second]).mean()), rel=1e-5)
    with torch.no_grad():
        values = algo.critic(obs)
    assert v_loss.item() == pytest.approx(float(0.5 * ((values - returns) ** 2).mean()), rel=1e-5)
    assert approx_kl == pytest.approx(0.5 - math.log(1.5), rel=1e-4)  # (r − 1) − log r
    assert clipfrac == 1.0


def test_surrogate_normalises_advantages_per_minibatch():
    algo = make_algorithm(DPPO, {**SMALL, "ft_denoising_steps": 2, "gamma_denoising": 1.0})
    obs = torch.rand(2, 4) * 2 - 1
    _, extras = algo.act(obs, deterministic=False)
    with torch.no_grad():
        old = algo._log_probs(extras["chains"], obs)
    # ratio 1: pg_loss = −mean(Â) over (B, K'), and the normalised [1, 3] is [−0.7071, 0.7071]: mean 0
    pg, _, kl, clipfrac = algo._loss(obs, extras["chains"], torch.zeros(2), torch.tensor([1.0, 3.0]), old)
    assert pg.item() == pytest.approx(0.0, abs=1e-6)
    assert kl == pytest.approx(0.0, abs=1e-6) and clipfrac == 0.0


# --- the update ------------------------------------------------------------------------------------
def test_update_takes_epochs_times_minibatches_steps_unless_the_kl_stops_it():
    # 3 steps · 4 envs = 12 samples, batch 6: 2 minibatches × 3 epochs = 6 steps
    params: dict[str, Any] = {**SMALL, "batch_size": 6, "update_epochs": 3, "target_kl": None, "actor_lr": 1e-2}
    algo = make_algorithm(DPPO, params)
    dppo_rollout(algo, 3)
    assert algo.update(0)["grad_steps"] == 6
    # the first minibatch's policy is the rollout's (KL ≈ 0); after one step at lr 1e-2 the second one's
    # KL exceeds 1e-6: that step is taken, then the update stops, epochs included
    stopped = make_algorithm(DPPO, {**params, "target_kl": 1e-6})
    dppo_rollout(stopped, 3)
    metrics = stopped.update(0)
    assert metrics["grad_steps"] == 2
    assert metrics["approx_kl"] > 1e-6 / 2  # the mean of the two steps' KL, the second above 1e-6


def test_critic_warmup_freezes_the_actor_and_the_base_network_always():
    algo = make_algorithm(DPPO, {**SMALL, "batch_size": 6, "update_epochs": 1, "n_critic_warmup_itr": 1})
    base, actor, critic = snapshot(algo.policy.network), snapshot(algo.actor_ft), snapshot(algo.critic)
    dppo_rollout(algo, 3)
    assert algo.update(0)["grad_steps"] == 2
    assert unchanged(actor, algo.actor_ft)
    assert not unchanged(critic, algo.critic)
    critic = snapshot(algo.critic)
    dppo_rollout(algo, 3)
    algo.update(1)
    assert not unchanged(actor, algo.actor_ft)
    assert not unchanged(critic, algo.critic)
    assert unchanged(base, algo.policy.network)  # the first K − K' denoising steps stay pre-trained


# --- the reward scaler -----------------------------------------------------------------------------
def test_running_reward_scaler_by_hand():
    scaler = RunningRewardScaler(2, gamma=0.5)
    rewards = torch.tensor([[1.0, 0.0], [2.0, 4.0]])
    dones = torch.tensor([[True, False], [False, False]])
    # running discounted returns: t = 0: (1, 0), env 0 ends; t = 1: (2, 0·0.5 + 4) = (2, 4)
    # the four returns: mean 1.75, variance 2.1875, merged with the prior (count 1e-4, mean 0, var 1)
    count = 4 + 1e-4
    var = (1e-4 * 1.0 + 4 * 2.1875 + 1.75**2 * 1e-4 * 4 / count) / count
    scaled = scaler(rewards, dones)
    assert torch.allclose(scaled, rewards / math.sqrt(var + 1e-8), rtol=1e-6)
    assert scaler.ret.tolist() == [2.0, 4.0]
    assert float(scaler.mean) == pytest.approx(4 * 1.75 / count)


def test_running_reward_scaler_matches_one_batched_update_and_clips():
    # the reference updates its running statistics once per iteration, with every return of it
    torch.manual_seed(0)
    rewards = torch.randn(6, 3)
    dones = torch.zeros(6, 3, dtype=torch.bool)
    dones[2, 1] = True
    scaler = RunningRewardScaler(3)
    scaled = scaler(rewards, dones)
    ret, returns = torch.zeros(3, dtype=torch.float64), []
    for t in range(6):
        ret = 0.99 * ret + rewards[t].double()  # the scaler's own γ = 0.99
        returns.append(ret.clone())
        ret = ret * (~dones[t]).double()
    batch = torch.cat(returns)
    count = batch.numel() + 1e-4
    mean = batch.mean() * batch.numel() / count
    var = (1e-4 + batch.var(unbiased=False) * batch.numel() + batch.mean() ** 2 * 1e-4 * batch.numel() / count) / count
    assert float(scaler.mean) == pytest.approx(float(mean), rel=1e-9)
    assert float(scaler.var) == pytest.approx(float(var), rel=1e-9)
    assert torch.allclose(scaled, (rewards.double() / torch.sqrt(var + 1e-8)).float(), rtol=1e-6)

    # one reward of 1 among 600 zero returns: std ≈ 1/√600, so 1 scales to ≈ 24 and is clipped to 10
    sparse = torch.zeros(200, 3)
    sparse[-1, 0] = 1.0
    scaled = RunningRewardScaler(3)(sparse, torch.zeros(200, 3, dtype=torch.bool))
    assert scaled[-1].tolist() == [10.0, 0.0, 0.0] and not scaled[:-1].any()


# --- GAE at episode ends ---------------------------------------------------------------------------
REWARDS = torch.tensor([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]])
VALUES = torch.tensor([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
# env 0 is truncated after t = 1 (its own final state has V = 5, the next episode starts with V = 3);
# env 1 terminates at t = 1
NEXT_VALUES = torch.tensor([[2.0, 2.0], [5.0, 5.0], [4.0, 4.0]])
TERMINATED = torch.tensor([[False, False], [False, True], [False, False]])
TRUNCATED = torch.tensor([[False, False], [True, False], [False, False]])


def test_gae_bootstraps_a_truncation_from_its_own_final_state_and_stops_there():
    # γ = 0.9, λ = 0.5. env 0: δ = (1 + 1.8 − 1, 1 + 4.5 − 2, 1 + 3.6 − 3) = (1.8, 3.5, 1.6)
    #   A = (1.8 + 0.45·3.5, 3.5, 1.6) = (3.375, 3.5, 1.6)
    # env 1: δ1 = 1 − 2 = −1 (no bootstrap); A = (1.8 − 0.45, −1, 1.6) = (1.35, −1, 1.6)
    out = gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED, TRUNCATED, gamma=0.9, lam=0.5)
    assert torch.allclose(out, torch.tensor([[3.375, 1.35], [3.5, -1.0], [1.6, 1.6]]))


def test_the_reference_bootstraps_a_truncation_from_the_next_episodes_first_state():
    next_values = reference_next_values(VALUES, NEXT_VALUES, TRUNCATED)
    assert next_values.tolist() == [[2.0, 2.0], [3.0, 5.0], [4.0, 4.0]]  # the last row has no next row
    # env 0: δ1 = 1 + 2.7 − 2 = 1.7 and the trace runs on: A = (1.8 + 0.45·2.42, 1.7 + 0.45·1.6, 1.6)
    no_cut = torch.zeros_like(TRUNCATED)
    out = gae(REWARDS, VALUES, next_values, TERMINATED, no_cut, gamma=0.9, lam=0.5)
    assert torch.allclose(out, torch.tensor([[2.889, 1.35], [2.42, -1.0], [1.6, 1.6]]))


@pytest.mark.parametrize("reference", [False, True])
def test_update_hands_gae_the_bootstrap_its_switch_names(monkeypatch: pytest.MonkeyPatch, reference: bool):
    algo = make_algorithm(DPPO, {**SMALL, "batch_size": 6, "reference_truncation_bootstrap": reference})
    dppo_rollout(algo, 3, truncate_at=0)
    steps = list(algo._rollout)
    with torch.no_grad():  # the critic as gae sees it, before any minibatch step
        own_final = algo.critic(steps[0].next_obs)
        following = algo.critic(steps[1].obs)
    calls = record_calls(monkeypatch, dppo, "gae")
    algo.update(0)
    (call,) = calls
    _, values, next_values, terminated, trace_cut, *_ = call.args
    assert torch.allclose(values[1], following)
    assert torch.allclose(next_values[0], following if reference else own_final)
    assert not torch.allclose(own_final, following)
    assert not terminated.any()
    assert bool(trace_cut[0].all()) is not reference and not trace_cut[1:].any()


def test_the_reference_bootstraps_the_last_truncation_from_what_the_envs_continue_from():
    continuation = torch.tensor([7.0, 8.0])
    truncated = TRUNCATED.clone()
    truncated[-1] = torch.tensor([True, False])
    next_values = reference_next_values(VALUES, NEXT_VALUES, truncated, continuation)
    assert next_values.tolist() == [[2.0, 2.0], [3.0, 5.0], [7.0, 4.0]]
