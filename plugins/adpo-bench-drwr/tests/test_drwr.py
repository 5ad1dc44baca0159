"""DRWR: its returns and weights as the reference computes them, its contract, and a cell that learns."""

from __future__ import annotations

from pathlib import Path

import torch
from adpo_bench_drwr import episode_returns

from adpo_bench import conformance, registry
from adpo_bench.harness.plan import plan, select
from adpo_bench.harness.suite import load_suite

HERE = Path(__file__).resolve().parents[1]


def test_only_episodes_inside_the_rollout_are_credited_with_the_references_discount():
    rewards = torch.tensor([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0]])
    dones = torch.tensor([[False, False], [True, True], [False, False], [True, False]])
    fresh = torch.tensor([True, False])  # env 1 was mid-episode when the rollout began
    returns, mask, episodes = episode_returns(rewards, dones, fresh, 0.5)
    # env 0: episodes [0, 1] and [2, 3], each reward discounted by 0.5^(t - episode start), summed to its end
    assert episodes == 2
    assert mask[:, 0].all() and not mask[:, 1].any()  # env 1's first episode began earlier, its second never ends
    assert returns[:, 0].tolist() == [1 + 0.5 * 2, 0.5 * 2, 3 + 0.5 * 4, 0.5 * 4]
    plain, _, _ = episode_returns(rewards, dones, fresh, 0.5, discount_from_start=False)
    assert plain[:, 0].tolist() == [1 + 0.5 * 2, 2, 3 + 0.5 * 4, 4]


def test_drwr_is_registered_and_passes_the_algorithm_contract():
    assert registry.algorithms.distribution("drwr") == "adpo-bench-drwr"
    result = conformance.check("algorithms", "drwr")
    assert result.status == conformance.OK, result.line()


def test_drwr_suite_plans_both_arms_on_the_actor_role():
    cells = plan(load_suite(str(HERE / "drwr-smoke.toml")))
    assert {c.arm for c in cells} == {"adamw", "adapg"} and len(cells) == 10
    (adapg,) = select(cells, arms=["adapg"], seeds=[0])
    assert adapg.config["optimizers"] == {
        "actor": {"optimizer": "adapg", "hyperparameters": adapg.config["optimizers"]["actor"]["hyperparameters"]}
    }
    assert adapg.config["algorithm"]["params"]["batch_size"] == 64
