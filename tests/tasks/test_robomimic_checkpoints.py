"""The shipped robomimic checkpoints: pinned by hash, acting in their task with its dims, and scoring the
pre-trained success rates the README states (50 episodes, slow; a few Lift episodes by default)."""

from __future__ import annotations

import pytest

from adpo_bench import registry
from adpo_bench.harness.evaluate import evaluate_checkpoint
from adpo_bench.tasks.robomimic import TASKS

from ..helpers import (
    assert_shipped_checkpoint_acts,
    assert_success_rate_matches,
    evaluate_as_the_cli_does,
    readme_pretrained_success,
)

pytest.importorskip("robosuite")

README_EPISODES = 50  # `adpo-bench evaluate <task>-mh-bc --episodes 50`


@pytest.mark.parametrize("name", sorted(TASKS))
def test_shipped_checkpoint_matches_its_hash_and_acts_in_its_task(name: str):
    assert registry.tasks.get(name).act_dim == 7
    assert_shipped_checkpoint_acts(name, chunks=3)


def test_the_lift_checkpoint_succeeds_in_some_of_a_few_episodes():
    # a policy fed wrongly normalised observations, or acting at random, never lifts the cube
    result = evaluate_checkpoint("lift-mh-bc", episodes=6)
    assert result["episodes"] == 6
    assert 0 < result["success_rate"]


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TASKS))
def test_the_readmes_pretrained_success_over_50_episodes(name: str):
    result = evaluate_as_the_cli_does(f"{name}-mh-bc", README_EPISODES)
    assert result["episodes"] == README_EPISODES
    readme = readme_pretrained_success(name, "manipulation")
    assert_success_rate_matches(result["success_rate"], readme, result["episodes"])
