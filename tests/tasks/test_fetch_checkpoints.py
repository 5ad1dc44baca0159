"""The shipped Fetch checkpoints: pinned by hash, acting in their task with its dims, succeeding in some of a
few episodes, and scoring the pre-trained success rates the README states (50 episodes, slow)."""

from __future__ import annotations

import pytest

from adpo_bench.harness.evaluate import evaluate_checkpoint
from adpo_bench.tasks.fetch import TASKS

from ..helpers import (
    assert_shipped_checkpoint_acts,
    assert_success_rate_matches,
    evaluate_as_the_cli_does,
    readme_pretrained_success,
)

pytest.importorskip("gymnasium_robotics")


@pytest.mark.parametrize("task", sorted(TASKS))
def test_shipped_checkpoint_matches_its_hash_and_acts_in_its_task(task: str):
    assert_shipped_checkpoint_acts(task, chunks=3)


def test_the_pick_and_place_checkpoint_succeeds_in_some_of_a_few_episodes():
    # a policy fed wrongly normalised observations, or acting at random, never places the block
    assert evaluate_checkpoint("fetch-pick-and-place-expert-bc", episodes=12)["success_rate"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("task", sorted(TASKS))
def test_the_readmes_pretrained_success_over_50_episodes(task: str):
    result = evaluate_as_the_cli_does(f"{task}-expert-bc", 50)
    assert result["episodes"] == 50
    assert_success_rate_matches(result["success_rate"], readme_pretrained_success(task, "Fetch"), result["episodes"])
