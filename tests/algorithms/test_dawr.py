"""DAWR: TD(λ) targets, AWR weights, the critic's loss and minibatches, the reference switches, a resumed run
through the harness."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import torch

from adpo_bench.algorithms import dawr
from adpo_bench.algorithms.dawr import (
    DAWR,
    all_pairs_value_loss,
    awr_actor_loss,
    awr_weights,
    normalize,
    reference_td_successors,
    td_lambda_targets,
    value_loss,
)

from .helpers import check_resume_matches, make_algorithm, record_calls, rollout, snapshot, unchanged


# --- the math --------------------------------------------------------------------------------------
def test_td_lambda_targets_by_hand():
    # env 0 terminates at t = 2; env 1 is cut (truncated) after t = 1.  γ = 0.9, λ = 0.5, α = 0.8.
    rewards = torch.tensor([[1.0, 1.0], [2.0, 1.0], [3.0, 1.0]])
    values = torch.tensor([[0.5, 0.0], [1.0, 0.0], [1.5, 0.0]])
    next_values = torch.tensor([[1.0, 1.0], [1.5, 2.0], [2.0, 3.0]])
    terminated = torch.tensor([[False, False], [False, False], [True, False]])
    cut = torch.tensor([[False, False], [False, True], [False, False]])
    # env 0: δ = (1 + 0.9·1 − 0.5, 2 + 0.9·1.5 − 1, 3 + 0 − 1.5) = (1.4, 2.35, 1.5)
    #        GAE = (1.4 + 0.45·3.025, 2.35 + 0.45·1.5, 1.5) = (2.76125, 3.025, 1.5)
    #        target = V + 0.8·GAE = (2.709, 3.42, 2.7)
    # env 1: δ = (1.9, 2.8, 3.7); the cut stops the trace at t = 1: GAE = (1.9 + 0.45·2.8, 2.8, 3.7)
    #        target = 0.8·GAE = (2.528, 2.24, 2.96)
    expected = torch.tensor([[2.709, 2.528], [3.42, 2.24], [2.7, 2.96]])
    out = td_lambda_targets(rewards, values, next_values, terminated, cut, gamma=0.9, lam=0.5, alpha=0.8)
    assert torch.allclose(out, expected, atol=1e-5)


def test_td_lambda_targets_match_the_reference_recursion_inside_an_episode():
    torch.manual_seed(0)
    T, n, gamma, lam, alpha = 6, 3, 0.99, 0.95, 0.95
    rewards, values = torch.randn(T, n), torch.randn(T, n)
    terminated = torch.zeros(T, n, dtype=torch.bool)
    terminated[3, 1] = True
    next_values = torch.cat([values[1:], torch.randn(1, n)])  # the successor is the next row
    # the reference's td_values: val = α·δ + γλ(1 − term)·val, target = val + V
    expected = torch.zeros(T, n)
    val = torch.zeros(n)
    for t in range(T - 1, -1, -1):
        not_term = (~terminated[t]).float()
        delta = rewards[t] + gamma * next_values[t] * not_term - values[t]
        val = alpha * delta + gamma * lam * not_term * val
        expected[t] = val + values[t]
    no_cut = torch.zeros(T, n, dtype=torch.bool)
    out = td_lambda_targets(rewards, values, next_values, terminated, no_cut, gamma, lam, alpha)
    assert torch.allclose(out, expected, atol=1e-5)


def test_awr_weights_exponentiate_and_clamp():
    adv = torch.tensor([-1.0, 0.0, 0.2, 1.0])
    # exp(−10), exp(0), exp(2), exp(10) = 22026 → clamped at 100
    expected = torch.tensor([4.539993e-05, 1.0, 7.389056, 100.0])
    assert torch.allclose(awr_weights(adv, beta=10.0, max_weight=100.0), expected, rtol=1e-5)


def test_advantages_are_normalised_with_the_unbiased_std():
    # mean 2, unbiased std 1
    assert torch.allclose(normalize(torch.tensor([1.0, 2.0, 3.0])), torch.tensor([-1.0, 0.0, 1.0]), atol=1e-5)


def test_actor_and_critic_losses_by_hand():
    assert awr_actor_loss(torch.tensor([1.0, 2.0]), torch.tensor([3.0, 0.5])).item() == pytest.approx(2.0)
    assert value_loss(torch.tensor([1.0, 2.0]), torch.tensor([0.0, 4.0])).item() == pytest.approx(2.5)


def test_the_reference_critic_loss_is_the_mean_over_all_state_target_pairs():
    values = torch.tensor([1.0, 2.0], requires_grad=True)
    targets = torch.tensor([0.0, 4.0])
    # pairs (V_i − td_j)²: (1−0)² = 1, (1−4)² = 9, (2−0)² = 4, (2−4)² = 4 → 18 / 4
    loss = all_pairs_value_loss(values, targets)
    assert loss.item() == pytest.approx(4.5)
    assert value_loss(values, targets).item() == pytest.approx(2.5)  # the per-sample loss: (1 + 4) / 2
    # what the reference computes: a (B, 1) critic output against (B,) targets, broadcast
    assert loss.item() == pytest.approx(torch.mean((values[:, None] - targets) ** 2).item())
    # ∂/∂V_i = (2/B)(V_i − mean td): every value is pulled to the batch's mean target, 2
    loss.backward()
    assert torch.allclose(values.grad, torch.tensor([-1.0, 0.0]))


def test_reference_td_successors_take_the_next_row_stop_only_at_terminations_and_end_on_the_own_state():
    values = torch.tensor([[0.5, 1.0], [2.0, 3.0], [4.0, 5.0]])
    terminated = torch.tensor([[False, True], [False, False], [False, True]])
    next_values, ends, cut = reference_td_successors(values, terminated)
    assert torch.equal(next_values, torch.tensor([[2.0, 3.0], [4.0, 5.0], [4.0, 5.0]]))
    assert ends.tolist() == terminated.tolist()  # the last row is not made terminal
    assert not cut.any()


def test_the_reference_bootstraps_the_buffers_last_row_from_its_own_states_value():
    # td_values, by hand: its next_value starts as state_values[-1] (0 where terminated[-1]), so the last
    # row's target is V + α·(r + γ·V(s_{T-1}) − V); a row after it would have bootstrapped from V(s_T).
    algo = make_algorithm(DAWR, {"buffer_size": 10, "reference_td_bootstrap": True, "td_alpha": 0.8})
    with torch.no_grad():
        list(algo.critic.parameters())[-1].add_(1.0)  # the output bias: V well away from 0
    rollout(algo, 2, n_envs=4)
    data = algo.buffer.ordered()
    data["terminated"][-1, 3] = True
    values, targets = algo._td_targets(data, DAWR._episode_cuts(data))
    reward, gamma, alpha = data["reward"][-1], algo.gamma, 0.8
    own = torch.where(data["terminated"][-1], 0.0, values[-1])
    assert torch.allclose(targets[-1], values[-1] + alpha * (reward + gamma * own - values[-1]), atol=1e-6)
    unbootstrapped = values[-1] + alpha * (reward - values[-1])
    assert (targets[-1, :3] - unbootstrapped[:3]).abs().min() > 0.1  # what the project had before
    assert torch.allclose(targets[-1, 3], unbootstrapped[3])


def test_reference_td_bootstrap_matches_the_reference_recursion_across_a_truncation():
    algo = make_algorithm(DAWR, {"buffer_size": 10, "reference_td_bootstrap": True, "td_alpha": 0.8})
    rollout(algo, 3)  # one episode per env, truncated at t = 2
    rollout(algo, 2)  # the next episodes
    data = algo.buffer.ordered()
    data["terminated"][3, 1] = True
    values, targets = algo._td_targets(data, DAWR._episode_cuts(data))
    # the reference's td_values: next = V[t + 1]·(1 − done[t]), at the last row V[-1]·(1 − done[-1]);
    # val = α·δ + γλ(1 − done[t])·val
    gamma, lam, alpha = algo.gamma, 0.95, 0.8
    rewards, dones = data["reward"], data["terminated"].float()
    expected = torch.zeros_like(values)
    val = torch.zeros(values.shape[1])
    for t in range(values.shape[0] - 1, -1, -1):
        next_value = values[min(t + 1, values.shape[0] - 1)] * (1 - dones[t])
        val = alpha * (rewards[t] + gamma * next_value - values[t]) + gamma * lam * (1 - dones[t]) * val
        expected[t] = val + values[t]
    assert torch.allclose(targets, expected, atol=1e-5)
    fixed = make_algorithm(DAWR, {"buffer_size": 10, "td_alpha": 0.8})
    fixed.critic.load_state_dict(algo.critic.state_dict())
    _, fixed_targets = fixed._td_targets(data, DAWR._episode_cuts(data))
    assert not torch.allclose(fixed_targets[2], expected[2])  # the fix bootstraps the truncation from its own end


# --- the algorithm ---------------------------------------------------------------------------------
def test_episode_cuts_find_truncations_resets_and_the_buffer_end():
    algo = make_algorithm(DAWR, {"buffer_size": 10})
    rollout(algo, 3)  # one episode, truncated at t = 2
    rollout(algo, 2)  # a fresh reset whose last step is not truncated
    data = algo.buffer.ordered()
    data["truncated"][4] = False
    cut = DAWR._episode_cuts(data)
    assert cut[:, 0].tolist() == [False, False, True, False, True]
    assert cut.all(dim=1).tolist() == cut[:, 0].tolist()


def test_update_step_counts_and_the_reference_critic_sampling(monkeypatch: pytest.MonkeyPatch):
    algo = make_algorithm(DAWR, {"batch_size": 4, "replay_ratio": 8, "buffer_size": 10})
    rollout(algo, 3)
    metrics = algo.update(0)
    # 3·4·8 / 4 = 24 actor steps, 24 // 4 = 6 critic steps
    assert metrics["grad_steps"] == 24 and metrics["critic_grad_steps"] == 6
    assert metrics["buffer_steps"] == 3

    quirky = make_algorithm(DAWR, {"batch_size": 64, "reference_critic_sampling": True})
    fixed = make_algorithm(DAWR, {"batch_size": 64})
    # the reference draws critic rows from range(buffer steps) in the flattened (steps × envs) buffer
    assert int(quirky._critic_indices(3, 12).max()) < 3
    assert int(fixed._critic_indices(3, 12).max()) >= 3


@pytest.mark.parametrize("reference", [False, True])
def test_the_critic_steps_on_the_loss_its_switch_names(reference: bool):
    # 3·4·4 / 4 = 12 actor steps → 12 // 4 = 3 critic steps; the warm-up keeps the actor out
    params = {"batch_size": 4, "replay_ratio": 4, "n_critic_warmup_itr": 1, "reference_critic_loss": reference}
    algo = make_algorithm(DAWR, params)
    rollout(algo, 3)
    data = algo.buffer.ordered()
    obs = data["obs"].reshape(12, -1)
    critic = copy.deepcopy(algo.critic)
    optimizer = torch.optim.AdamW(critic.parameters(), lr=algo.config.critic_lr, weight_decay=0.0)
    _, targets = algo._td_targets(data, DAWR._episode_cuts(data))
    loss_fn = all_pairs_value_loss if reference else value_loss
    torch.manual_seed(7)
    expected = []
    for _ in range(3):
        idx = torch.randint(0, 12, (4,))
        loss = loss_fn(critic(obs[idx]), targets.reshape(12)[idx])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        expected.append(loss.item())
    torch.manual_seed(7)
    metrics = algo.update(0)
    assert metrics["critic_grad_steps"] == 3
    assert metrics["critic_loss"] == pytest.approx(sum(expected) / 3, rel=1e-5)
    for a, b in zip(critic.parameters(), algo.critic.parameters(), strict=True):
        assert torch.allclose(a, b, atol=1e-6)


def test_the_clamped_fraction_and_mean_weight_are_those_of_the_weights_used(monkeypatch: pytest.MonkeyPatch):
    # max weight 1 clamps exactly the minibatch advantages above their mean: some of them, not all
    algo = make_algorithm(DAWR, {"batch_size": 8, "replay_ratio": 4, "max_adv_weight": 1.0})
    rollout(algo, 3)
    calls = record_calls(monkeypatch, dawr, "awr_weights")
    metrics = algo.update(0)
    weights = [c.result for c in calls]
    assert len(weights) == metrics["grad_steps"] == 6
    expected_frac = sum(float((w >= 1.0).float().mean()) for w in weights) / 6
    assert metrics["awr_clamped_frac"] == pytest.approx(expected_frac, rel=1e-6)
    assert 0.0 < expected_frac < 1.0
    assert metrics["awr_weight_mean"] == pytest.approx(sum(float(w.mean()) for w in weights) / 6, rel=1e-6)
    assert all(torch.all(w <= 1.0) for w in weights)


def test_warmup_trains_only_the_critic():
    algo = make_algorithm(DAWR, {"batch_size": 4, "replay_ratio": 2, "n_critic_warmup_itr": 1})
    rollout(algo, 3)
    actor_before, critic_before = snapshot(algo.policy.network), snapshot(algo.critic)
    metrics = algo.update(0)
    assert metrics["grad_steps"] == 0 and "actor_loss" not in metrics
    assert unchanged(actor_before, algo.policy.network)
    assert not unchanged(critic_before, algo.critic)


# --- through the harness ---------------------------------------------------------------------------
def test_dawr_cell_resumes_exactly(tmp_path: Path):
    params = "batch_size = 32\nreplay_ratio = 2\nbuffer_size = 15\ncritic_dims = [32, 32, 32]"
    reference = check_resume_matches(tmp_path, "dawr", DAWR, params)
    rows = reference.iterations()
    assert all(r["grad_steps"] == 5 and r["critic_grad_steps"] == 1 for r in rows)
    assert [r["buffer_steps"] for r in rows] == [10, 15, 15, 15]  # the buffer wrapped around
    optimizers = reference.read_cell()["cell"]["config"]["optimizers"]
    assert optimizers["actor"]["optimizer"] == "adapg" and optimizers["critic"]["optimizer"] == "adamw"
