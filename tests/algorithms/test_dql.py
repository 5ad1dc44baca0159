"""DQL: the normalised Q loss, where its BC term looks, the unclamped a_new, a resumed run."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from adpo_bench.algorithms.dql import DQL, dql_q_loss

from .helpers import check_resume_matches, fill, make_algorithm, record_calls, snapshot, unchanged


def test_q_loss_normalises_by_the_other_heads_mean_magnitude():
    q1 = torch.tensor([1.0, 3.0], requires_grad=True)
    q2 = torch.tensor([-2.0, 4.0], requires_grad=True)
    loss = dql_q_loss(q1, q2, swap=torch.tensor(False))
    assert loss.item() == pytest.approx(-2.0 / 3.0)  # −mean(1, 3) / mean(2, 4)
    loss.backward()
    assert torch.allclose(q1.grad, torch.tensor([-1 / 6, -1 / 6]))  # −1/(2·3) each
    assert torch.equal(q2.grad, torch.zeros(2))  # the normaliser is detached
    assert dql_q_loss(q1, q2, swap=torch.tensor(True)).item() == pytest.approx(-0.5)  # −mean(−2, 4) / mean(1, 3)


@pytest.mark.parametrize("own_samples", [False, True])
def test_bc_term_uses_buffer_actions_unless_reproducing_the_reference(
    monkeypatch: pytest.MonkeyPatch, own_samples: bool
) -> None:
    algo = make_algorithm(DQL, {"batch_size": 4, "critic_dims": [16, 16], "bc_on_own_samples": own_samples}, n_steps=2)
    calls = record_calls(monkeypatch, algo.policy, "denoising_loss")
    obs, buffer_actions = torch.rand(4, 4), torch.rand(4, 4, 2) * 2 - 1
    bc_loss, q_loss = algo._actor_loss(obs, buffer_actions)
    bc_actions = calls[0].args[0]
    assert (bc_actions is buffer_actions) is not own_samples
    assert bc_actions.requires_grad is own_samples  # a fresh sample carries the gradient of all K steps
    (bc_loss + q_loss).backward()
    assert all(p.grad is None for p in algo.critic.parameters())
    assert all(p.grad is not None for p in algo.actor.parameters())


def test_only_the_differentiable_sample_is_left_unclamped(monkeypatch: pytest.MonkeyPatch):
    params = {"batch_size": 4, "replay_ratio": 1, "n_critic_warmup_itr": 0, "critic_dims": [16, 16]}
    algo = make_algorithm(DQL, params, n_steps=2)
    fill(algo)
    calls = record_calls(monkeypatch, algo.policy, "sample")
    algo.act(torch.rand(4, 4), deterministic=False)
    assert [(c.grad_enabled, c.kwargs.get("clip", True)) for c in calls] == [(False, True)]  # acting clamps
    calls.clear()
    algo.update(0)
    # per grad step: the critic's next actions (no grad, clamped), then a_new (with grad, unclamped)
    assert [(c.grad_enabled, c.kwargs.get("clip", True)) for c in calls] == [(False, True), (True, False)] * 2


def test_dql_update_trains_only_the_critic_in_warmup_then_both_networks():
    # one grad step per update (2 steps · 4 envs / batch 8), so the target's EMA step can be checked exactly
    params = {"batch_size": 8, "replay_ratio": 1, "n_critic_warmup_itr": 1, "critic_dims": [16, 16]}
    algo = make_algorithm(DQL, params, n_steps=2)
    fill(algo)
    for iteration, actor_trains in ((0, False), (1, True)):
        actor, critic, target = snapshot(algo.actor), snapshot(algo.critic), snapshot(algo.critic_target)
        metrics = algo.update(iteration)
        assert metrics["grad_steps"] == 1
        assert unchanged(actor, algo.actor) is not actor_trains
        assert not unchanged(critic, algo.critic)
        # target ← (1 − τ)·target + τ·critic, τ = 0.005, after the critic's step
        for old, new, now in zip(target, algo.critic_target.parameters(), algo.critic.parameters(), strict=True):
            assert torch.allclose(new, old + 0.005 * (now - old), atol=1e-7)
        if actor_trains:
            assert metrics["bc_loss"] > 0.0  # a denoising MSE
            assert math.isfinite(metrics["q_loss"]) and metrics["q_loss"] != 0.0
        else:
            assert set(metrics) == {"critic_loss", "grad_steps"}


def test_dql_cell_resumes_exactly(tmp_path: Path):
    params = "batch_size = 16\nreplay_ratio = 1\nn_critic_warmup_itr = 1\nbuffer_size = 800\ncritic_dims = [32, 32]"
    check_resume_matches(tmp_path, "dql", DQL, params)
