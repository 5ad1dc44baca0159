"""The example plugin's optimizers: Lion against steps computed by hand, and each through adpo-bench's contract."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from adpo_bench_example.lion import Lion

from adpo_bench import conformance, registry
from adpo_bench.harness.plan import plan
from adpo_bench.harness.suite import load_suite

HERE = Path(__file__).resolve().parents[1]


def test_lion_takes_the_papers_step_computed_by_hand():
    theta = torch.nn.Parameter(torch.tensor([0.5, -1.0, 0.0]))
    opt = Lion([theta], lr=0.1, betas=(0.9, 0.99), weight_decay=0.5)
    # step 1, m = 0: c = 0.1 g = [0.02, -0.03, 0], sign [1, -1, 0];
    # theta = theta - 0.1 (sign + 0.5 theta) = [0.375, -0.85, 0]; m = 0.01 g = [0.002, -0.003, 0]
    theta.grad = torch.tensor([0.2, -0.3, 0.0])
    opt.step()
    assert torch.allclose(theta.detach(), torch.tensor([0.375, -0.85, 0.0]))
    assert torch.allclose(opt.state[theta]["exp_avg"], torch.tensor([0.002, -0.003, 0.0]))
    # step 2: c = 0.9 m + 0.1 g = [-0.0082, -0.0327, 0.04], sign [-1, -1, 1];
    # theta = [0.375 + 0.08125, -0.85 + 0.1425, -0.1]; m = 0.99 m + 0.01 g = [0.00098, -0.00597, 0.004]
    theta.grad = torch.tensor([-0.1, -0.3, 0.4])
    opt.step()
    assert torch.allclose(theta.detach(), torch.tensor([0.45625, -0.7075, -0.1]))
    assert torch.allclose(opt.state[theta]["exp_avg"], torch.tensor([0.00098, -0.00597, 0.004]))


def test_lion_refuses_bad_hyperparameters():
    p = [torch.nn.Parameter(torch.ones(1))]
    with pytest.raises(ValueError, match="betas"):
        Lion(p, betas=(0.9, 1.0))
    with pytest.raises(ValueError, match="lr"):
        Lion(p, lr=-1.0)


@pytest.mark.parametrize("name", ["lion", "radam", "sgd-nesterov"])
def test_installed_optimizers_pass_the_contract(name: str):
    assert registry.optimizers.distribution(name) == "adpo-bench-example"
    result = conformance.check("optimizers", name)
    assert result.status == conformance.OK, result.line()


def test_lion_suite_gives_lion_its_own_learning_rate():
    cells = plan(load_suite(str(HERE / "lion-smoke.toml")))
    lion = next(c for c in cells if c.arm == "lion")
    adamw = next(c for c in cells if c.arm == "adamw")
    assert lion.config["optimizers"]["actor"]["optimizer"] == "lion"
    assert lion.config["optimizers"]["critic"]["optimizer"] == "adamw"
    assert lion.config["algorithm"]["params"]["actor_lr"] == 3e-5
    assert adamw.config["algorithm"]["params"]["actor_lr"] == 3e-4
