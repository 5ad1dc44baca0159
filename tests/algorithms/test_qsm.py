"""QSM: the score-matching actor loss, the two-head Q score, the critic's next actions, a resumed run."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import Tensor, nn

from adpo_bench.algorithms.qsm import QSM, mean_q_gradient, qsm_actor_loss

from .helpers import check_resume_matches, fill, make_algorithm, record_calls


def test_actor_loss_matches_minus_eps_to_the_scaled_q_score():
    eps_pred = torch.tensor([[[1.0, 2.0]]])
    q_grad = torch.tensor([[[0.1, -0.1]]])
    # −ε − 10·g = (−1 − 1, −2 + 1) = (−2, −1); mean of squares = (4 + 1)/2
    assert qsm_actor_loss(eps_pred, q_grad, q_grad_coeff=10.0).item() == pytest.approx(2.5)


class _QuadraticCritic(nn.Module):
    """Q1 = Σa², Q2 = Σa: scores 2a and 1."""

    def __init__(self) -> None:
        super().__init__()
        self.w = nn.Parameter(torch.ones(()))

    def forward(self, obs: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
        return self.w * (actions**2).sum(dim=(1, 2)), actions.sum(dim=(1, 2))


def test_q_score_is_the_mean_of_the_two_heads_gradients_per_sample():
    critic = _QuadraticCritic()
    actions = torch.tensor([[[0.2, -0.4]], [[1.0, 0.0]]])
    grad = mean_q_gradient(critic, torch.zeros(2, 1), actions)
    # (2a + 1)/2 = a + 0.5
    assert torch.allclose(grad, torch.tensor([[[0.7, 0.1]], [[1.5, 0.5]]]))
    assert critic.w.grad is None and not actions.requires_grad


def test_critic_target_uses_a_noisy_sample_of_the_current_policy(monkeypatch: pytest.MonkeyPatch):
    params = {"batch_size": 4, "replay_ratio": 1, "n_critic_warmup_itr": 0, "critic_dims": [16, 16]}
    algo = make_algorithm(QSM, params, n_steps=2)
    fill(algo)
    calls = record_calls(monkeypatch, algo.policy, "sample")
    metrics = algo.update(0)
    assert metrics["grad_steps"] == 2 and "actor_loss" in metrics
    assert [(bool(c.kwargs["deterministic"]), c.kwargs.get("network_for_step")) for c in calls] == [
        (False, None),
        (False, None),
    ]


def test_qsm_cell_resumes_exactly(tmp_path: Path):
    params = "batch_size = 16\nreplay_ratio = 1\nn_critic_warmup_itr = 1\nbuffer_size = 100\ncritic_dims = [32, 32]"
    check_resume_matches(tmp_path, "qsm", QSM, params)
