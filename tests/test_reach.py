"""The fast task: its dynamics, reset semantics, reference scores, and its demonstrations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from adpo_bench.datasets.minari_io import DatasetError, load_transitions
from adpo_bench.datasets.reach_demos import DATASET_ID, make_reach_medium
from adpo_bench.tasks import reach


def _rollout(policy, n=4096, seed=123):
    env = reach.ReachVectorEnv(n, seed)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    total = np.zeros(n)
    for _ in range(reach.EPISODE_STEPS // reach.ACT_STEPS):
        obs, reward, terminated, truncated, info = env.step(policy(obs, rng))
        total += reward
    assert truncated.all() and not terminated.any()
    return total.mean(), info["success"].mean()


def _straight(obs, rng):
    pos, goal = obs[:, :2] * reach.ARENA, obs[:, 2:] * reach.ARENA
    chunk = np.zeros((len(obs), reach.ACT_STEPS, 2))
    for k in range(reach.ACT_STEPS):
        delta = goal - pos
        dist = np.linalg.norm(delta, axis=1, keepdims=True)
        chunk[:, k] = delta / np.maximum(dist, 1e-9) * np.minimum(1.0, dist / reach.SPEED)
        pos = pos + reach.SPEED * chunk[:, k]
    return chunk


def test_reference_scores_are_what_the_policies_get():
    random_return, _ = _rollout(lambda obs, rng: rng.uniform(-1, 1, (len(obs), reach.ACT_STEPS, 2)))
    optimal_return, optimal_success = _rollout(_straight)
    assert random_return == pytest.approx(reach.RANDOM_RETURN, abs=0.3)
    assert optimal_return == pytest.approx(reach.OPTIMAL_RETURN, abs=0.3)
    assert optimal_success == 1.0


def test_step_semantics():
    env = reach.ReachVectorEnv(3, seed=0)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3, 4) and obs.dtype == np.float32 and np.abs(obs).max() <= 1
    still = np.zeros((3, reach.ACT_STEPS, 2), np.float32)
    nxt, reward, terminated, truncated, info = env.step(still)
    np.testing.assert_allclose(nxt, obs)  # no motion
    dist = np.linalg.norm((obs[:, :2] - obs[:, 2:]) * reach.ARENA, axis=1)
    np.testing.assert_allclose(reward, -reach.ACT_STEPS * dist, rtol=1e-5)
    huge = np.full((3, reach.ACT_STEPS, 2), 10.0, np.float32)  # clipped to [-1, 1], norm capped at 1
    before = env._pos.copy()
    env.step(huge)
    np.testing.assert_allclose(np.linalg.norm(env._pos - before, axis=1), reach.ACT_STEPS * reach.SPEED, rtol=1e-6)


def test_episode_end_resets_in_the_same_step_and_keeps_the_final_obs():
    env = reach.ReachVectorEnv(2, seed=5)
    obs, _ = env.reset(seed=5)
    for _ in range(reach.EPISODE_STEPS // reach.ACT_STEPS - 1):
        obs, *_ = env.step(np.zeros((2, reach.ACT_STEPS, 2)))
    nxt, _, _, truncated, info = env.step(np.zeros((2, reach.ACT_STEPS, 2)))
    assert truncated.all()
    np.testing.assert_allclose(info["final_obs"], obs)  # the episode's last observation
    assert not np.allclose(nxt[:, 2:], obs[:, 2:])  # new goals after the reset


def test_seeding_is_deterministic():
    a = reach.ReachVectorEnv(4).reset(seed=9)[0]
    b = reach.ReachVectorEnv(4).reset(seed=9)[0]
    c = reach.ReachVectorEnv(4).reset(seed=10)[0]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_demonstrations_round_trip_through_the_minari_loader(tmp_path: Path):
    manifest = make_reach_medium(tmp_path, n_episodes=20)
    data = load_transitions(DATASET_ID, root=tmp_path)
    assert len(data) == manifest["total_steps"] == 20 * reach.EPISODE_STEPS
    assert data.observations.shape == (800, 4) and data.actions.shape == (800, 2)
    assert data.truncations.sum() == 20 and not data.terminations.any()
    np.testing.assert_array_equal(data.observations[1:40], data.next_observations[:39])
    assert reach.RANDOM_RETURN < data.episode_returns.mean() < reach.OPTIMAL_RETURN


def test_missing_or_corrupt_dataset_gives_a_clear_error(tmp_path: Path):
    with pytest.raises(DatasetError, match="adpo-bench data make"):
        load_transitions(DATASET_ID, root=tmp_path)
    make_reach_medium(tmp_path, n_episodes=5)
    hdf5 = tmp_path / DATASET_ID / "data" / "main_data.hdf5"
    hdf5.write_bytes(hdf5.read_bytes()[: hdf5.stat().st_size // 2])
    with pytest.raises(DatasetError, match="corrupt"):
        load_transitions(DATASET_ID, root=tmp_path)
    with pytest.raises(DatasetError, match="cannot be read"):
        load_transitions(DATASET_ID, root=tmp_path, verify=False)
