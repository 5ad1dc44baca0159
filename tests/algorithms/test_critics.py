"""The clipped double-Q pieces DIPO, QSM, DQL and IDQL share."""

from __future__ import annotations

import pytest
import torch
from torch import Tensor, nn

from adpo_bench.algorithms.critics import double_q_loss, double_q_step, double_q_target, fit_double_q


def test_double_q_target_takes_the_min_and_stops_at_termination():
    reward = torch.tensor([1.0, 2.0, -1.0])
    terminated = torch.tensor([False, True, False])
    next_q1 = torch.tensor([3.0, 5.0, -2.0])
    next_q2 = torch.tensor([4.0, 1.0, -4.0])
    # 1 + 0.9·min(3, 4) = 3.7;  2 + 0 (terminated);  −1 + 0.9·min(−2, −4) = −4.6
    expected = torch.tensor([3.7, 2.0, -4.6])
    assert torch.allclose(double_q_target(reward, terminated, next_q1, next_q2, gamma=0.9), expected)


def test_double_q_loss_sums_the_two_heads_mean_squared_errors():
    q1, q2, target = torch.tensor([1.0, 2.0]), torch.tensor([0.0, 4.0]), torch.tensor([1.0, 3.0])
    # head 1: (0² + 1²)/2 = 0.5; head 2: (1² + 1²)/2 = 1
    assert double_q_loss(q1, q2, target).item() == pytest.approx(1.5)


class _ConstantCritic(nn.Module):
    """Q1 = c1, Q2 = c2 whatever the input: a step moves each constant towards the target."""

    def __init__(self, c1: float, c2: float) -> None:
        super().__init__()
        self.c = nn.Parameter(torch.tensor([c1, c2]))

    def forward(self, obs: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
        ones = torch.ones(obs.shape[0])
        return self.c[0] * ones, self.c[1] * ones


def test_fit_double_q_steps_both_heads_towards_the_target():
    critic = _ConstantCritic(1.0, 0.0)
    optimizer = torch.optim.SGD(critic.parameters(), lr=0.25)
    loss = fit_double_q(critic, optimizer, torch.zeros(2, 3), torch.zeros(2, 1), torch.tensor([2.0, 2.0]))
    # loss (1 − 2)² + (0 − 2)² = 5; gradients 2·(c − 2) = (−2, −4): c ← c − 0.25·grad = (1.5, 1)
    assert loss.item() == pytest.approx(5.0) and not loss.requires_grad
    assert torch.allclose(critic.c.detach(), torch.tensor([1.5, 1.0]))


def test_double_q_step_bootstraps_from_the_target_critic_only():
    critic, critic_target = _ConstantCritic(0.0, 0.0), _ConstantCritic(4.0, 2.0).requires_grad_(False)
    optimizer = torch.optim.SGD(critic.parameters(), lr=0.25)
    batch = {
        "obs": torch.zeros(2, 3),
        "actions": torch.zeros(2, 1),
        "reward": torch.tensor([1.0, 1.0]),
        "terminated": torch.tensor([False, True]),
        "next_obs": torch.zeros(2, 3),
    }
    loss = double_q_step(critic, critic_target, optimizer, batch, torch.zeros(2, 1), gamma=0.5)
    # y = (1 + 0.5·min(4, 2), 1) = (2, 1); loss = 2·mean((0 − y)²) = 5; gradient per head 2·mean(0 − y) = −3
    assert loss.item() == pytest.approx(5.0)
    assert torch.allclose(critic.c.detach(), torch.tensor([0.75, 0.75]))
    assert torch.equal(critic_target.c, torch.tensor([4.0, 2.0]))
