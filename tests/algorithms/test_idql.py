"""IDQL: the expectile and Q losses, candidate selection, the warm-up, a resumed run through the harness."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import Tensor, nn

from adpo_bench.algorithms.idql import IDQL, expectile_loss, exploration_weights, value_backup

from .helpers import check_resume_matches, make_algorithm, record_calls, rollout, snapshot, unchanged


# --- the math --------------------------------------------------------------------------------------
def test_expectile_loss_weights_positive_residuals_by_tau():
    diff = torch.tensor([2.0, -1.0, 0.0])
    # (0.8·4 + 0.2·1 + 0.2·0) / 3
    assert expectile_loss(diff, tau=0.8).item() == pytest.approx(3.4 / 3)


def test_value_backup_stops_at_termination():
    reward = torch.tensor([1.0, 2.0, -1.0])
    terminated = torch.tensor([False, True, False])
    next_v = torch.tensor([3.0, 5.0, -2.0])
    # 1 + 0.9·3 = 3.7;  2 + 0 (terminated);  −1 + 0.9·(−2) = −2.8
    assert torch.allclose(value_backup(reward, terminated, next_v, gamma=0.9), torch.tensor([3.7, 2.0, -2.8]))


def test_exploration_weights_favour_positive_advantages():
    adv = torch.tensor([0.5, -0.1, 0.0])
    assert torch.allclose(exploration_weights(adv, 0.7), torch.tensor([0.7, 0.3, 0.3]))


# --- candidate selection ---------------------------------------------------------------------------
class _SumCritic(nn.Module):
    """min(Q1, Q2) = Σa: the best candidate is the one with the largest action sum."""

    def forward(self, obs: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
        s = actions.sum(dim=(1, 2))
        return s, s + 1.0


class _ZeroValue(nn.Module):
    def forward(self, obs: Tensor) -> Tensor:
        return torch.zeros(obs.shape[0])


def test_evaluation_takes_the_argmax_of_the_target_q(monkeypatch: pytest.MonkeyPatch):
    algo = make_algorithm(IDQL, {"num_sample": 5})
    algo.critic_q_target = _SumCritic()
    calls = record_calls(monkeypatch, algo.policy, "sample")
    obs = torch.rand(3, 4)
    actions, _ = algo.act(obs, deterministic=True)
    candidates = calls[0].result[0].view(5, 3, 4, 2)  # candidate k of observation b is row k·3 + b
    best = candidates.sum(dim=(2, 3)).argmax(dim=0)
    assert actions.shape == (3, 4, 2)
    assert torch.equal(actions, candidates[best, torch.arange(3)])


def test_training_draws_candidates_by_their_expectile_weights(monkeypatch: pytest.MonkeyPatch):
    algo = make_algorithm(IDQL, {"num_sample": 4, "exploration_weight": 1 - 1e-9})
    algo.critic_q_target, algo.critic_v = _SumCritic(), _ZeroValue()
    calls = record_calls(monkeypatch, algo.policy, "sample")
    obs = torch.rand(64, 4)
    actions, _ = algo.act(obs, deterministic=False)
    sums = calls[0].result[0].view(4, 64, 4, 2).sum(dim=(2, 3))
    chosen = actions.sum(dim=(1, 2))
    # with almost all weight on advantages > 0 (here Σa > 0), a candidate with Σa > 0 is picked
    # wherever one exists, and always one of the observation's own candidates
    has_positive = (sums > 0).any(dim=0)
    assert (chosen[has_positive] > 0).all()
    assert ((sums - chosen[None]).abs().min(dim=0).values < 1e-6).all()


def test_exploration_weight_must_leave_every_candidate_a_chance():
    with pytest.raises(ValueError, match="exploration_weight"):
        make_algorithm(IDQL, {"exploration_weight": 1.0})


# --- updates ---------------------------------------------------------------------------------------
def test_warmup_steps_the_critics_and_the_target_but_not_the_actor():
    algo = make_algorithm(
        IDQL,
        {"batch_size": 4, "replay_ratio": 1, "n_critic_warmup_itr": 1, "critic_tau": 0.5, "critic_dims": [16, 16, 16]},
    )
    rollout(algo, 3)
    actor, q, q_target, v = (
        snapshot(m) for m in (algo.policy.network, algo.critic_q, algo.critic_q_target, algo.critic_v)
    )
    metrics = algo.update(0)
    assert metrics["grad_steps"] == 3 and metrics["actor_grad_steps"] == 0 and "actor_loss" not in metrics
    assert unchanged(actor, algo.policy.network)
    assert not unchanged(q, algo.critic_q)
    assert not unchanged(q_target, algo.critic_q_target) and not unchanged(v, algo.critic_v)
    metrics = algo.update(1)
    assert metrics["actor_grad_steps"] == 3 and not unchanged(actor, algo.policy.network)


def test_idql_cell_resumes_exactly(tmp_path: Path):
    params = (
        "batch_size = 32\nreplay_ratio = 2\nbuffer_size = 15\nnum_sample = 3\nn_critic_warmup_itr = 1\n"
        "critic_dims = [32, 32, 32]"
    )
    reference = check_resume_matches(tmp_path, "idql", IDQL, params)
    rows = reference.iterations()
    assert [r["actor_grad_steps"] for r in rows] == [0, 5, 5, 5] and all(r["grad_steps"] == 5 for r in rows)
    optimizers = reference.read_cell()["cell"]["config"]["optimizers"]
    assert {role: o["optimizer"] for role, o in optimizers.items()} == {
        "actor": "adapg",
        "critic_q": "adamw",
        "critic_v": "adamw",
    }


def test_minibatches_survive_a_checkpoint_of_a_wrapped_buffer():
    algo = make_algorithm(IDQL, {"buffer_size": 4})
    rollout(algo, 3)
    rollout(algo, 3)  # 6 steps into 4 rows: the oldest row is no longer row 0
    other = make_algorithm(IDQL, {"buffer_size": 4})
    other.load_extra_state(algo.extra_state())
    torch.manual_seed(3)
    first = algo._sample(32)
    torch.manual_seed(3)
    second = other._sample(32)
    assert all(torch.equal(first[k], second[k]) for k in first)
