"""The MuJoCo tasks: dims, chunking, episode ends inside a chunk, truncation, seeding, normalisation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from adpo_bench.specs import TaskSpec
from adpo_bench.tasks.base import Normalization
from adpo_bench.tasks.mujoco import (
    ACT_STEPS,
    D4RL_SCORES,
    ENV_IDS,
    EPISODE_STEPS,
    HALFCHEETAH,
    HOPPER,
    TASKS,
    WALKER2D,
    MujocoVectorEnv,
    make_single_env,
)


def normalization(obs_dim: int, act_dim: int, act_low: float = -0.8, act_high: float = 0.6) -> Normalization:
    """Bounds like a data set's: observations within ±5, actions in a sub-range of the env's."""
    return Normalization(
        obs_min=np.linspace(-5.0, -2.0, obs_dim),
        obs_max=np.linspace(2.0, 5.0, obs_dim),
        act_min=np.full(act_dim, act_low),
        act_max=np.full(act_dim, act_high),
    )


def random_chunks(rng: np.random.Generator, count: int, n_envs: int, act_dim: int) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, (count, n_envs, ACT_STEPS, act_dim)).astype(np.float32)


@pytest.mark.parametrize("spec", list(TASKS.values()), ids=list(TASKS))
def test_spec_matches_env(spec: TaskSpec) -> None:
    env = gym.make(ENV_IDS[spec.name])
    assert (spec.obs_dim, spec.act_dim) == (env.observation_space.shape[0], env.action_space.shape[0])
    assert env.spec.max_episode_steps == spec.max_episode_steps == EPISODE_STEPS
    env.close()
    assert (spec.family, spec.version, spec.act_steps, spec.gamma, spec.has_success) == ("gym", 1, 4, 0.99, False)
    assert (spec.score_min, spec.score_max) == D4RL_SCORES[spec.name]
    assert spec.default_checkpoint == f"{spec.name}-medium-bc"
    assert spec.normalized_score(spec.score_max) == pytest.approx(1.0)


def test_specs_dims() -> None:
    assert [(s.name, s.obs_dim, s.act_dim) for s in (HOPPER, WALKER2D, HALFCHEETAH)] == [
        ("hopper", 11, 3),
        ("walker2d", 17, 6),
        ("halfcheetah", 17, 6),
    ]


@pytest.mark.parametrize("spec", list(TASKS.values()), ids=list(TASKS))
def test_reset_and_step_dims(spec: TaskSpec) -> None:
    env = spec.make_env(3, 0, normalization(spec.obs_dim, spec.act_dim))
    obs, _ = env.reset()
    assert obs.shape == (3, spec.obs_dim) and obs.dtype == np.float32
    assert env.action_space.shape == (3, ACT_STEPS, spec.act_dim)
    assert (env.num_envs, env.obs_dim, env.act_dim, env.act_steps) == (3, spec.obs_dim, spec.act_dim, ACT_STEPS)
    rng = np.random.default_rng(0)
    for chunk in random_chunks(rng, 5, 3, spec.act_dim):
        obs, reward, terminated, truncated, info = env.step(chunk)
        assert obs.shape == (3, spec.obs_dim) and obs.dtype == np.float32
        assert reward.shape == (3,) and reward.dtype == np.float64
        assert terminated.dtype == np.bool_ and truncated.dtype == np.bool_ and terminated.shape == (3,)
        assert info["final_obs"].shape == (3, spec.obs_dim) and info["final_obs"].dtype == np.float32
        assert info["success"].dtype == np.bool_ and not info["success"].any()
        assert ((info["env_steps"] >= 1) & (info["env_steps"] <= ACT_STEPS)).all()
    env.close()


def test_normalization_is_required() -> None:
    with pytest.raises(ValueError, match="normalization"):
        HOPPER.make_env(2, 0, None)


def test_observations_are_normalized() -> None:
    norm = normalization(11, 3)
    env = HOPPER.make_env(1, 4, norm)
    obs, _ = env.reset()
    raw = gym.make("Hopper-v5")
    raw_obs, _ = raw.reset(seed=4)
    np.testing.assert_allclose(obs[0], norm.normalize_obs(raw_obs), atol=1e-6)
    env.close()


def test_actions_are_clipped_then_unnormalized() -> None:
    wrapper = make_single_env("Hopper-v5", normalization(11, 3, act_low=-0.5, act_high=0.5))
    np.testing.assert_allclose(wrapper.raw_actions(np.ones((4, 3))), 0.5, atol=1e-5)
    np.testing.assert_allclose(wrapper.raw_actions(-np.ones((4, 3))), -0.5, atol=1e-5)
    np.testing.assert_array_equal(wrapper.raw_actions(np.full((4, 3), 7.0)), wrapper.raw_actions(np.ones((4, 3))))
    wide = make_single_env("Hopper-v5", normalization(11, 3, act_low=-3.0, act_high=3.0))
    np.testing.assert_array_equal(wide.raw_actions(np.ones((4, 3))), 1.0)  # the env's own bounds


def test_normalization_round_trips() -> None:
    rng = np.random.default_rng(1)
    observations = rng.normal(0.0, 3.0, (500, 11))
    actions = rng.uniform(-1.0, 1.0, (500, 3))
    norm = Normalization.from_data(observations, actions)
    scaled = norm.normalize_obs(observations)
    assert scaled.min() >= -1.0 - 1e-6 and scaled.max() <= 1.0
    np.testing.assert_allclose(norm.unnormalize_obs(scaled), observations, atol=1e-5)
    np.testing.assert_allclose(norm.unnormalize_action(norm.normalize_action(actions)), actions, atol=1e-6)


def _raw_episode(seed: int, chunks: np.ndarray, norm: Normalization) -> tuple[list[float], list[np.ndarray], int]:
    """Replays ``chunks`` (chunk by chunk) in an unwrapped env until its episode ends."""
    converter = make_single_env("Hopper-v5", norm)
    raw = gym.make("Hopper-v5")
    raw.reset(seed=seed)
    rewards, observations = [], []
    for action in np.concatenate([converter.raw_actions(chunk) for chunk in chunks]):
        obs, reward, terminated, truncated, _ = raw.step(action)
        rewards.append(float(reward))
        observations.append(obs)
        if terminated or truncated:
            break
    return rewards, observations, len(rewards)


def test_termination_mid_chunk_stops_the_chunk() -> None:
    norm = normalization(11, 3)
    for seed in range(20):
        chunks = random_chunks(np.random.default_rng(seed), 100, 1, 3)[:, 0]
        rewards, observations, length = _raw_episode(seed, chunks, norm)
        if length % ACT_STEPS:
            break
    else:
        pytest.fail("no random Hopper episode ended mid-chunk")
    last_chunk = length // ACT_STEPS
    env = HOPPER.make_env(1, seed, norm)
    env.reset()
    for k in range(last_chunk):
        _, _, terminated, _, info = env.step(chunks[k][None])
        assert not terminated[0] and info["env_steps"][0] == ACT_STEPS
    obs, reward, terminated, truncated, info = env.step(chunks[last_chunk][None])
    assert terminated[0] and not truncated[0]
    assert info["env_steps"][0] == length % ACT_STEPS
    assert reward[0] == pytest.approx(sum(rewards[last_chunk * ACT_STEPS :]))
    np.testing.assert_allclose(info["final_obs"][0], norm.normalize_obs(observations[-1]), atol=1e-6)
    assert not np.allclose(obs[0], info["final_obs"][0])  # the env was reset in the same step
    env.close()


def test_truncation_at_1000_steps_keeps_the_final_obs() -> None:
    norm = normalization(17, 6)
    chunks = random_chunks(np.random.default_rng(2), EPISODE_STEPS // ACT_STEPS, 2, 6)
    env = HALFCHEETAH.make_env(2, 7, norm)
    env.reset()
    for chunk in chunks[:-1]:
        _, _, terminated, truncated, _ = env.step(chunk)
        assert not (terminated | truncated).any()
    obs, _, terminated, truncated, info = env.step(chunks[-1])
    assert truncated.all() and not terminated.any()
    converter = make_single_env("HalfCheetah-v5", norm)
    raw = gym.make("HalfCheetah-v5")
    raw.reset(seed=7)
    for chunk in chunks[:, 0]:
        for action in converter.raw_actions(chunk):
            raw_obs, *_ = raw.step(action)
    np.testing.assert_allclose(info["final_obs"][0], norm.normalize_obs(raw_obs), atol=1e-5)
    assert not np.allclose(obs, info["final_obs"])
    env.close()


def test_truncation_mid_chunk() -> None:
    env = MujocoVectorEnv("HalfCheetah-v5", 1, 0, normalization(17, 6), max_episode_steps=10)
    env.reset()
    steps = [env.step(np.zeros((1, ACT_STEPS, 6))) for _ in range(3)]
    assert [int(s[4]["env_steps"][0]) for s in steps] == [4, 4, 2]
    assert [bool(s[3][0]) for s in steps] == [False, False, True]
    env.close()


def _rollout(env: MujocoVectorEnv, chunks: np.ndarray, seed: int | None = None) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for chunk in chunks:
        obs, reward, terminated, truncated, info = env.step(chunk)
        trace += [obs, info["final_obs"], reward[:, None], terminated[:, None], truncated[:, None]]
    return np.concatenate(trace, axis=1)


def test_same_seed_same_rollout() -> None:
    norm = normalization(11, 3)
    chunks = random_chunks(np.random.default_rng(3), 40, 3, 3)
    first = _rollout(HOPPER.make_env(3, 5, norm), chunks)
    second = _rollout(HOPPER.make_env(3, 5, norm), chunks)
    np.testing.assert_array_equal(first, second)
    other = _rollout(HOPPER.make_env(3, 6, norm), chunks)
    assert not np.array_equal(first, other)


def test_reset_seed_makes_the_vector_env_deterministic() -> None:
    norm = normalization(11, 3)
    chunks = random_chunks(np.random.default_rng(4), 30, 2, 3)
    env = HOPPER.make_env(2, None, norm)
    np.testing.assert_array_equal(_rollout(env, chunks, seed=11), _rollout(env, chunks, seed=11))
    env.close()


def test_env_i_is_seeded_seed_plus_i() -> None:
    norm = normalization(11, 3)
    obs, _ = HOPPER.make_env(3, 20, norm).reset()
    for i in range(3):
        alone, _ = HOPPER.make_env(1, 20 + i, norm).reset()
        np.testing.assert_array_equal(obs[i], alone[0])


@pytest.mark.parametrize("name", ["hopper", "halfcheetah"])
def test_saved_state_continues_episodes_exactly(name: str):
    from adpo_bench import registry

    task = registry.tasks.get(name)
    norm = Normalization(
        -3 * np.ones(task.obs_dim), 3 * np.ones(task.obs_dim), -np.ones(task.act_dim), np.ones(task.act_dim)
    )
    rng = np.random.default_rng(0)
    chunks = [rng.uniform(-1, 1, (3, task.act_steps, task.act_dim)) for _ in range(60)]
    original = task.make_env(3, 0, norm)
    original.reset(seed=4)
    for chunk in chunks[:20]:
        original.step(chunk)
    state = original.get_state()
    restored = task.make_env(3, 0, norm)
    restored.reset(seed=99)
    restored.set_state(state)
    for chunk in chunks[20:]:
        a, b = original.step(chunk), restored.step(chunk)
        for x, y in zip(a[:4], b[:4], strict=True):
            np.testing.assert_array_equal(x, y)
