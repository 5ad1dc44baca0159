"""DIPO: the action guidance, the optimizer roles, the buffer write-back, a resumed run."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor, nn

from adpo_bench.algorithms.dipo import DIPO, guide_actions

from .helpers import OptimizerRequest, check_resume_matches, fill, make_algorithm, snapshot, unchanged


# --- action guidance -----------------------------------------------------------------------------
class _ToyCritic(nn.Module):
    """Q1 = Σa + obs₀, Q2 = obs₁·Σa + obs₂: obs picks which head is the min and its slope."""

    def forward(self, obs: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
        s = actions.sum(dim=(1, 2))
        return s + obs[:, 0], obs[:, 1] * s + obs[:, 2]


def test_guidance_ascends_the_min_head_with_adam_and_clamps():
    obs = torch.tensor([[0.0, 1.0, 10.0], [10.0, -1.0, 0.0]])  # sample 0: min is Q1 (slope +1); 1: Q2 (−1)
    actions = torch.zeros(2, 4, 2)
    actions[0, 0, 0] = 0.95
    guided = guide_actions(
        _ToyCritic(), obs, actions, lambda p: torch.optim.Adam(p, lr=0.1, eps=1e-5), steps=3, max_grad_norm=0.8
    )
    # Adam on a constant gradient moves every coordinate by lr per step: ±0.3 after 3 steps,
    # and 0.95 stops at the clamp 1.0.
    expected = torch.full((2, 4, 2), 0.3)
    expected[1] = -0.3
    expected[0, 0, 0] = 1.0
    assert torch.allclose(guided, expected, atol=1e-3)
    assert torch.equal(actions[0, 0, 0], torch.tensor(0.95))  # the input is not modified


def test_guidance_clips_the_batch_gradient_norm():
    obs = torch.tensor([[0.0, 1.0, 10.0], [0.0, 1.0, 10.0]])
    actions = torch.zeros(2, 4, 2)
    guided = guide_actions(_ToyCritic(), obs, actions, lambda p: torch.optim.SGD(p, lr=1.0), steps=1, max_grad_norm=0.8)
    # gradient 1 on 16 coordinates has norm 4; clipped to 0.8 it is 0.2 per coordinate
    assert torch.allclose(guided, torch.full((2, 4, 2), 0.2))


# --- the algorithm ---------------------------------------------------------------------------------
def test_dipo_asks_the_harness_for_its_action_optimizer_and_writes_guided_actions_back():
    requests: list[OptimizerRequest] = []
    params = {"batch_size": 4, "replay_ratio": 1, "n_critic_warmup_itr": 0, "action_lr": 0.05, "critic_dims": [16, 16]}
    algo = make_algorithm(DIPO, params, n_steps=2, requests=requests)
    assert [r[0] for r in requests] == ["actor", "critic"]
    fill(algo)
    before = algo.buffer.data["actions"][: algo.buffer.size].clone()
    metrics = algo.update(0)
    assert metrics["grad_steps"] == 2 and metrics["action_shift"] > 0
    actions = [r for r in requests if r[0] == "action"]
    assert len(actions) == 2 and all(r[1] == 0.05 and r[2] == {"eps": 1e-5, "weight_decay": 0.0} for r in actions)
    assert not torch.equal(algo.buffer.data["actions"][: algo.buffer.size], before)


def test_dipo_warmup_trains_only_the_critic_and_acts_with_the_target_actor():
    params = {"batch_size": 4, "replay_ratio": 1, "n_critic_warmup_itr": 1, "critic_dims": [16, 16]}
    algo = make_algorithm(DIPO, params, n_steps=2)
    fill(algo)
    actor_before, critic_before = snapshot(algo.actor), snapshot(algo.critic)
    metrics = algo.update(0)
    assert "actor_loss" not in metrics
    assert unchanged(actor_before, algo.actor)
    assert not unchanged(critic_before, algo.critic)
    algo.update(1)
    obs = torch.rand(3, 4)
    torch.manual_seed(5)
    acted, _ = algo.act(obs, deterministic=True)
    torch.manual_seed(5)
    with torch.no_grad():
        target, _ = algo.policy.sample(obs, deterministic=True, network_for_step=lambda t: algo.actor_target)
    assert torch.equal(acted, target)


def test_dipo_cell_resumes_exactly(tmp_path: Path):
    params = "batch_size = 16\nreplay_ratio = 1\nn_critic_warmup_itr = 1\nbuffer_size = 800\ncritic_dims = [32, 32]"
    reference = check_resume_matches(tmp_path, "dipo", DIPO, params)
    record = reference.read_cell()["cell"]["config"]["optimizers"]
    assert record["actor"]["optimizer"] == "adapg" and record["action"]["optimizer"] == "adamw"
