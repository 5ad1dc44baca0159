"""The shipped MuJoCo checkpoints: pinned by hash, loadable, acting in their task, refused elsewhere, and
scoring the pre-trained returns the README states (20 episodes, slow; a few episodes by default)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from adpo_bench import registry
from adpo_bench.checkpoints.io import CheckpointError, load_checkpoint
from adpo_bench.harness.evaluate import evaluate_checkpoint
from adpo_bench.tasks.mujoco import TASKS

from ..helpers import assert_shipped_checkpoint_acts, evaluate_as_the_cli_does


@pytest.mark.parametrize("name", sorted(TASKS))
def test_shipped_checkpoint_matches_its_hash_and_acts_in_its_task(name: str):
    assert_shipped_checkpoint_acts(name, chunks=5)


def test_a_checkpoint_for_another_task_is_refused():
    walker = registry.checkpoints.get("walker2d-medium-bc")  # 17-dim observations, 6-dim actions
    with pytest.raises(CheckpointError, match="hopper"):
        load_checkpoint(walker, registry.tasks.get("hopper"))


README = Path(__file__).resolve().parents[2] / "README.md"
README_EPISODES = 20  # `adpo-bench evaluate <task>-medium-bc --episodes 20`


def readme_pretrained_return(task: str) -> tuple[float, float]:
    """(mean, std) of the pre-trained policy's return in the README's checkpoint table."""
    row = re.search(rf"^\| {task} \|[^|\n]*\| \*\*([\d.]+) ± ([\d.]+)\*\*", README.read_text(), re.MULTILINE)
    assert row, f"README.md: no pre-trained return for {task} in its checkpoint table"
    return float(row[1]), float(row[2])


@pytest.mark.parametrize("name", sorted(TASKS))
def test_a_few_episodes_score_near_the_readmes_pretrained_return(name: str):
    # 3 of the README's episodes' worth: the mean must lie within 4 standard errors of the README's mean,
    # which a policy acting at random, or one fed wrongly normalised observations, misses by far
    mean, std = readme_pretrained_return(name)
    result = evaluate_checkpoint(f"{name}-medium-bc", episodes=3)
    assert result["episodes"] == 3
    assert abs(result["return_mean"] - mean) <= 4 * std / math.sqrt(3), (result["return_mean"], mean)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TASKS))
def test_the_readmes_pretrained_return_over_20_episodes(name: str):
    # the README's command, in process with its one torch thread. On the box the README was measured on it
    # reproduces the figures to 0.1; on another CPU kind the episodes drift apart in floating point, so the
    # two means are two samples of the policy's return: their difference lies within 3 of its standard errors
    mean, std = readme_pretrained_return(name)
    result = evaluate_as_the_cli_does(f"{name}-medium-bc", README_EPISODES)
    assert result["episodes"] == README_EPISODES
    assert abs(result["return_mean"] - mean) <= 3 * std * math.sqrt(2 / README_EPISODES), (result["return_mean"], mean)
    assert abs(result["return_std"] - std) <= 0.5 * std, (result["return_std"], std)
