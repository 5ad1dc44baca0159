"""The shipped MuJoCo checkpoints: pinned by hash, loadable, acting in their task, refused elsewhere."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from adpo_bench import registry
from adpo_bench.checkpoints.io import CheckpointError, load_checkpoint
from adpo_bench.fileio import file_sha256
from adpo_bench.tasks.mujoco import TASKS


@pytest.mark.parametrize("name", sorted(TASKS))
def test_shipped_checkpoint_matches_its_hash_and_acts_in_its_task(name: str):
    task = registry.tasks.get(name)
    spec = registry.checkpoints.get(task.default_checkpoint)
    assert spec.task == name and spec.path.exists()
    assert file_sha256(spec.path) == spec.sha256
    policy, norm = load_checkpoint(spec, task)
    env = task.make_env(2, 0, norm)
    obs, _ = env.reset(seed=0)
    torch.manual_seed(0)
    with torch.no_grad():
        for _ in range(5):
            actions, _ = policy.sample(torch.from_numpy(obs), deterministic=True)
            assert actions.shape == (2, task.act_steps, task.act_dim)
            assert torch.all(actions.abs() <= 1.0)
            obs, reward, _, _, _ = env.step(actions.numpy())
            assert obs.shape == (2, task.obs_dim) and np.all(np.isfinite(reward))
    env.close()


def test_a_checkpoint_for_another_task_is_refused():
    walker = registry.checkpoints.get("walker2d-medium-bc")  # 17-dim observations, 6-dim actions
    with pytest.raises(CheckpointError, match="hopper"):
        load_checkpoint(walker, registry.tasks.get("hopper"))
