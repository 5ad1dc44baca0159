"""The replay schedule, the optimizer step and the metric means the algorithms share."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from adpo_bench.algorithms.common import grad_steps_per_iteration, gradient_step, mean_metrics


def test_grad_steps_follow_the_reference_formula():
    assert grad_steps_per_iteration(500, 40, 1000, 64) == 1280  # gym DIPO; DAWR: 1280 actor, 1280 // 4 = 320 critic
    assert grad_steps_per_iteration(500, 40, 1000, 16) == 320  # gym QSM / DQL
    assert grad_steps_per_iteration(500, 40, 1000, 128) == 2560  # gym IDQL
    assert grad_steps_per_iteration(300, 50, 1000, 128) == 1920  # robomimic can, IDQL
    assert grad_steps_per_iteration(10, 32, 128, 16) == 40  # the smoke suite's DAWR on reach
    assert grad_steps_per_iteration(10, 32, 128, 10) == 25  # the smoke suite's IDQL on reach
    assert grad_steps_per_iteration(10, 32, 128, 4) == 10
    assert grad_steps_per_iteration(10, 8, 1000, 1) == 1  # never zero


def test_grad_steps_take_a_fractional_replay_ratio():
    assert grad_steps_per_iteration(10, 32, 128, 2.4) == 6  # the smoke suite's DIPO and DQL on reach
    assert grad_steps_per_iteration(10, 32, 128, 2.5) == 6  # 6.25, floored
    # 10·40·18.4 / 64 is 115 exactly but 114.99999999999999 in floating point
    assert grad_steps_per_iteration(10, 40, 64, 18.4) == 115
    assert grad_steps_per_iteration(10, 8, 1000, 0.5) == 1  # never zero


def test_gradient_step_clips_the_modules_gradient_when_asked():
    layer = nn.Linear(2, 1, bias=False)
    nn.init.zeros_(layer.weight)
    optimizer = torch.optim.SGD(layer.parameters(), lr=1.0)
    loss = layer(torch.tensor([[3.0, 4.0]])).sum()  # gradient (3, 4), norm 5
    out = gradient_step(optimizer, loss, layer, max_grad_norm=1.0)
    assert torch.allclose(layer.weight, torch.tensor([[-0.6, -0.8]]))
    assert not out.requires_grad and out.item() == 0.0
    gradient_step(optimizer, layer(torch.tensor([[3.0, 4.0]])).sum())  # unclipped: a full step of (3, 4)
    assert torch.allclose(layer.weight, torch.tensor([[-3.6, -4.8]]))
    with pytest.raises(ValueError, match="max_grad_norm"):
        gradient_step(optimizer, layer(torch.ones(1, 2)).sum(), max_grad_norm=1.0)


def test_mean_metrics_keep_the_order_and_leave_out_empty_series():
    out = mean_metrics({"b": [torch.tensor(1.0), torch.tensor(2.0)], "skipped": [], "a": [torch.tensor(-1.0)]})
    assert list(out.items()) == [("b", 1.5), ("a", -1.0)]
