"""The pendulum plugin: its score constants, its demonstrations, its shipped checkpoint and the task contract."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from adpo_bench_pendulum import demos, task

from adpo_bench import conformance, registry
from adpo_bench.checkpoints.io import read_policy_file
from adpo_bench.datasets.loading import load_demonstrations
from adpo_bench.harness.plan import plan
from adpo_bench.harness.suite import load_suite
from adpo_bench.tasks.base import Normalization

HERE = Path(__file__).resolve().parents[1]


def test_score_bounds_are_the_random_and_expert_returns():
    assert demos.random_return(1000, 0) == pytest.approx(task.RANDOM_RETURN, abs=0.05)
    _, _, rewards = demos.rollout(1000, 0, medium=False)
    assert rewards.sum(axis=1).mean() == pytest.approx(task.EXPERT_RETURN, abs=0.05)


def test_medium_demonstrations_lie_between_random_and_expert_and_made_the_checkpoint(tmp_path: Path):
    manifest = demos.make_pendulum_medium(tmp_path, n_episodes=300)
    data = load_demonstrations(task.DATASET_ID, root=tmp_path)
    assert manifest["total_steps"] == len(data) == 300 * task.EPISODE_STEPS
    score = task.PENDULUM.normalized_score(float(data.episode_returns.mean()))
    assert score is not None and 0.4 < score < 0.7
    # the shipped checkpoint was cloned from exactly these demonstrations: its bounds are theirs
    _, normalization, provenance = read_policy_file(registry.checkpoints.get("pendulum-medium-bc").path)
    expected = Normalization.from_data(data.observations, data.actions)
    for key, value in expected.to_arrays().items():
        np.testing.assert_array_equal(normalization.to_arrays()[key], value)
    assert provenance["dataset_sha256"] == manifest["sha256"]


@pytest.mark.parametrize("kind,name", [("tasks", "pendulum"), ("checkpoints", "pendulum-medium-bc")])
def test_the_plugins_items_pass_their_contracts(kind: str, name: str):
    assert registry.ALL[kind].distribution(name) == "adpo-bench-pendulum"
    result = conformance.check(kind, name)
    assert result.status == conformance.OK, result.line()


def test_suite_plans_on_the_shipped_checkpoint():
    cells = plan(load_suite(str(HERE / "pendulum-smoke.toml")))
    assert len(cells) == 6 and {c.config["checkpoint"]["name"] for c in cells} == {"pendulum-medium-bc"}
