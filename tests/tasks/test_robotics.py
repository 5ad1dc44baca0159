"""The Gymnasium-Robotics tasks: dims, success, exact state restore, scripted experts, the Fetch data sets,
D4RL-layout Minari data made here, and the quiet import."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from adpo_bench import registry
from adpo_bench.datasets.fetch_demos import make_expert_demonstrations
from adpo_bench.datasets.fetch_experts import EXPERTS
from adpo_bench.datasets.loading import load_demonstrations
from adpo_bench.datasets.minari_io import DatasetError, fetch_dataset
from adpo_bench.policy.pretrain import config_for, pretrain
from adpo_bench.tasks import d4rl, fetch
from adpo_bench.tasks.base import Normalization

pytest.importorskip("gymnasium_robotics")

DIMS = {
    "fetch-push": (28, 4, 50),
    "fetch-pick-and-place": (28, 4, 50),
    "kitchen": (59, 9, 280),
    "pen": (45, 24, 100),
    "door": (39, 28, 200),
}


def identity(task: str) -> Normalization:
    obs_dim, act_dim, _ = DIMS[task]
    return Normalization.identity(obs_dim, act_dim)


@pytest.mark.parametrize("task", sorted(DIMS))
def test_task_builds_resets_and_steps_with_its_dims(task: str):
    obs_dim, act_dim, horizon = DIMS[task]
    spec = registry.tasks.get(task)
    assert (spec.obs_dim, spec.act_dim, spec.act_steps, spec.max_episode_steps) == (obs_dim, act_dim, 4, horizon)
    assert spec.has_success and spec.missing() is None
    env = spec.make_env(2, 0, identity(task))
    try:
        obs, _ = env.reset()
        assert obs.shape == (2, obs_dim) and obs.dtype == np.float32
        obs, reward, terminated, truncated, info = env.step(np.zeros((2, 4, act_dim)))
        assert obs.shape == (2, obs_dim) and reward.shape == (2,)
        assert info["env_steps"].tolist() == [4, 4] and not (terminated | truncated).any()
    finally:
        env.close()


@pytest.mark.parametrize("task", sorted(DIMS))
def test_state_restore_continues_exactly_in_another_env(task: str):
    spec = registry.tasks.get(task)
    env, other = spec.make_env(2, 3, identity(task)), spec.make_env(2, 77, identity(task))
    try:
        env.reset()
        other.reset()
        rng = np.random.default_rng(0)
        chunks = [rng.uniform(-1, 1, (2, 4, spec.act_dim)) for _ in range(16)]
        for chunk in chunks[:3]:
            env.step(chunk)
        other.set_state(env.get_state())
        for chunk in chunks[3:]:  # Fetch episodes end and reset inside these (13 chunks each)
            ours, theirs = env.step(chunk), other.step(chunk)
            np.testing.assert_array_equal(ours[0], theirs[0])
            np.testing.assert_array_equal(ours[1], theirs[1])
            np.testing.assert_array_equal(ours[4]["success"], theirs[4]["success"])
    finally:
        env.close()
        other.close()


def run_expert(task: str, episodes: int, seed: int = 0) -> list[bool]:
    """The scripted expert through the task's own chunked env (one action per chunk, true normalisation)."""
    env = fetch.FetchChunkedEnv(task, identity(task), act_steps=1)
    expert = EXPERTS[task](np.random.default_rng(seed))
    outcomes = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        expert.reset()
        info: dict = {}
        for _ in range(fetch.EPISODE_STEPS):
            obs, _, _, truncated, info = env.step(expert.act(obs)[None])
            if truncated:
                break
        outcomes.append(bool(info["success"]))
    env.close()
    return outcomes


@pytest.mark.parametrize("task", sorted(EXPERTS))
def test_scripted_expert_reaches_success(task: str):
    assert sum(run_expert(task, episodes=4)) >= 3


def test_an_episode_that_does_nothing_is_not_a_success():
    env = fetch.FetchChunkedEnv("fetch-push", identity("fetch-push"))
    env.reset(seed=1)
    for _ in range(13):
        _, reward, _, truncated, info = env.step(np.zeros((4, 4)))
    assert truncated and info["success"] is False and reward == -2.0  # the last chunk holds 2 steps


def test_adroit_success_needs_more_than_its_threshold_of_successful_steps():
    env = d4rl.AdroitChunkedEnv("door", identity("door"))
    env.reset(seed=0)
    for _ in range(25):
        env.track({"success": True})
    assert env.episode_success({}) is False
    env.track({"success": True})
    assert env.episode_success({}) is True
    env.reset(seed=0)
    assert env.successful_steps == 0


def test_kitchen_success_is_all_four_tasks_done():
    env = d4rl.KitchenChunkedEnv(identity("kitchen"))
    assert env.episode_success({"episode_task_completions": ["microwave", "kettle", "light switch"]}) is False
    assert env.episode_success({"episode_task_completions": list(d4rl.KITCHEN_TASKS)}) is True


def test_fetch_demonstrations_are_successes_in_minari_format(tmp_path: Path):
    manifest = make_expert_demonstrations("fetch-push", tmp_path, n_demos=4, progress=False)
    assert manifest["total_episodes"] == 4 and manifest["total_steps"] == 4 * 50
    assert manifest["provenance"]["attempts"] >= 4 and len(manifest["sha256"]) == 64
    data = load_demonstrations("adpo_bench/fetch-push/expert-v0", root=tmp_path)
    assert data.observations.shape == (200, 28) and data.actions.shape == (200, 4)
    assert (data.rewards.reshape(4, 50)[:, -1] == 0.0).all()  # every kept episode ends with the object at the goal
    again = make_expert_demonstrations("fetch-push", tmp_path / "again", n_demos=4, progress=False)
    assert again["sha256"] == manifest["sha256"]  # a function of its seed


def copied(observation: object) -> object:
    """Franka Kitchen returns the same arrays every step; the data must hold each step's values."""
    if isinstance(observation, dict):
        return {key: copied(value) for key, value in observation.items()}
    return np.array(observation)


def stacked(observations: list) -> object:
    """A list of (nested dict) observations as (nested dicts of) arrays, the layout Minari stores."""
    if isinstance(observations[0], dict):
        return {key: stacked([obs[key] for obs in observations]) for key in observations[0]}
    return np.stack(observations)


def write_d4rl_layout(task: str, root: Path, episodes: int = 3, steps: int = 12) -> str:
    """A small data set laid out as Minari's D4RL ones: the real env's spaces and spec, its raw
    observations (Franka Kitchen's dict with per-task goals), random actions."""
    from minari.data_collector import EpisodeBuffer

    from adpo_bench.datasets.minari_io import _minari_at
    from adpo_bench.tasks.gymnasium_robotics import import_robotics

    import_robotics()
    spec = d4rl.D4RL_TASKS[task]
    kwargs = {"tasks_to_complete": list(d4rl.KITCHEN_TASKS)} if task == "kitchen" else {}
    env = gym.make(spec.env_id, max_episode_steps=steps, disable_env_checker=True, **kwargs)
    rng = np.random.default_rng(0)
    buffers = []
    for i in range(episodes):
        obs, _ = env.reset(seed=i)
        observations, actions, rewards = [copied(obs)], [], []
        for _ in range(steps):
            action = rng.uniform(-1, 1, env.action_space.shape).astype(env.action_space.dtype)
            obs, reward, *_ = env.step(action)
            observations.append(copied(obs))
            actions.append(action)
            rewards.append(float(reward))
        buffers.append(
            EpisodeBuffer(
                id=i,
                seed=i,
                observations=stacked(observations),
                actions=np.stack(actions),
                rewards=rewards,
                terminations=[False] * steps,
                truncations=[False] * (steps - 1) + [True],
                infos={},
            )
        )
    with _minari_at(root) as minari:
        minari.create_dataset_from_buffers(spec.dataset, buffers, env=env, algorithm_name="random (test)")
    env.close()
    return spec.dataset


@pytest.mark.parametrize("task", ["kitchen", "pen"])
def test_a_d4rl_layout_data_set_loads_and_pretrains(task: str, tmp_path: Path):
    dataset = write_d4rl_layout(task, tmp_path)
    data = load_demonstrations(dataset, root=tmp_path)
    spec = registry.tasks.get(task)
    assert data.observations.shape == (36, spec.obs_dim) and data.actions.shape == (36, spec.act_dim)
    config = config_for(spec, n_updates=3, batch_size=8, mlp_dims=(32, 32, 32), ema_start=0)
    policy, sha = pretrain(spec, data, tmp_path / f"{task}.safetensors", config, progress=False)
    assert len(sha) == 64 and (tmp_path / f"{task}.safetensors").exists()
    env = spec.make_env(1, 0, Normalization.from_data(data.observations, data.actions))
    try:
        obs, _ = env.reset()
        import torch

        actions, _ = policy.sample(torch.as_tensor(obs), deterministic=True)
        assert actions.shape == (1, 4, spec.act_dim)
    finally:
        env.close()


def test_fetching_a_d4rl_data_set_offline_is_one_clear_error(tmp_path: Path):
    with pytest.raises(DatasetError, match="could not be fetched|needs `pip install"):
        fetch_dataset("D4RL/door/cloned-v2", root=tmp_path)
    assert not (tmp_path / "D4RL" / "door" / "cloned-v2" / "data").exists()


def test_gymnasium_robotics_prints_nothing():
    code = "from adpo_bench.tasks import fetch; fetch.make_raw_env('fetch-push').reset(seed=0)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout == "" and result.stderr == ""


def test_missing_gymnasium_robotics_is_a_reason_not_a_traceback(monkeypatch: pytest.MonkeyPatch):
    import importlib.util

    from adpo_bench.tasks import gymnasium_robotics

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None if name == "gymnasium_robotics" else real(name))
    assert "pip install 'adpo-bench[robotics]'" in (registry.tasks.get("fetch-push").missing() or "")
    assert gymnasium_robotics.robotics_missing() == registry.tasks.get("kitchen").missing()
