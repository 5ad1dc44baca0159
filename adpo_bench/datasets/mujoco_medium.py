"""Medium data sets for the MuJoCo tasks, made offline: ``adpo_bench/<task>/medium-v0``.

As D4RL's ``medium`` data: a SAC policy stopped at about a third of the expert return
(:mod:`adpo_bench.datasets.behaviour`) is rolled out with stochastic actions in ``n_envs``
Gymnasium envs, batching its predictions, until ``n_transitions`` transitions of whole episodes
are recorded (terminations and the 1000-step truncations as the env gives them, final
observations kept). Episodes still running when the count is reached are dropped.

:func:`load_remote_medium` reads Minari's own ``mujoco/<env>/medium-v0`` instead (needs network
and ``pip install 'adpo-bench[hub]'``); those are collected on the same ``-v5`` envs by other
policies, so the two are not interchangeable.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from numpy.typing import NDArray

from adpo_bench.datasets.behaviour import DEFAULT_MAX_STEPS, behaviour_seed, load_policy, train_behaviour
from adpo_bench.datasets.minari_io import Episode, Transitions, load_transitions, write_dataset
from adpo_bench.tasks.mujoco import D4RL_SCORES, ENV_IDS, EPISODE_STEPS, box

DATASET_IDS: dict[str, str] = {task: f"adpo_bench/{task}/medium-v0" for task in ENV_IDS}
REMOTE_IDS: dict[str, str] = {task: f"mujoco/{task}/medium-v0" for task in ENV_IDS}
N_TRANSITIONS = 1_000_000
ROLLOUT_ENVS = 20
DEFAULT_SEED = 0

ActionFn = Callable[[NDArray[np.float64]], NDArray[Any]]
"""Maps a batch of raw observations ``(n, obs_dim)`` to a batch of env actions ``(n, act_dim)``."""


class _EpisodeRecorder:
    """Per-env buffers of the episodes in progress, handed out as :class:`Episode` when they end."""

    def __init__(self, n_envs: int, obs_dim: int, act_dim: int, horizon: int, seed: int):
        self.observations = np.zeros((n_envs, horizon + 1, obs_dim), dtype=np.float32)
        self.actions = np.zeros((n_envs, horizon, act_dim), dtype=np.float32)
        self.rewards = np.zeros((n_envs, horizon), dtype=np.float64)
        self.terminations = np.zeros((n_envs, horizon), dtype=bool)
        self.truncations = np.zeros((n_envs, horizon), dtype=bool)
        self.t = np.zeros(n_envs, dtype=np.int64)
        self.rows = np.arange(n_envs)
        self.seeds: list[int | None] = [seed + i for i in range(n_envs)]  # only first episodes are seeded

    def start(self, obs: NDArray[Any]) -> None:
        self.observations[:, 0] = obs

    def record(
        self,
        actions: NDArray[Any],
        rewards: NDArray[Any],
        terminated: NDArray[Any],
        truncated: NDArray[Any],
        landed: NDArray[Any],
    ) -> None:
        rows, t = self.rows, self.t
        self.actions[rows, t] = actions
        self.rewards[rows, t] = rewards
        self.terminations[rows, t] = terminated
        self.truncations[rows, t] = truncated
        self.observations[rows, t + 1] = landed
        self.t += 1

    def pop(self, i: int, reset_obs: NDArray[Any]) -> Episode:
        steps = int(self.t[i])
        episode = Episode(
            observations=self.observations[i, : steps + 1].copy(),
            actions=self.actions[i, :steps].copy(),
            rewards=self.rewards[i, :steps].copy(),
            terminations=self.terminations[i, :steps].copy(),
            truncations=self.truncations[i, :steps].copy(),
            seed=self.seeds[i],
        )
        self.seeds[i] = None
        self.t[i] = 0
        self.observations[i, 0] = reset_obs
        return episode


def collect_episodes(
    env_id: str,
    act: ActionFn,
    n_transitions: int,
    *,
    n_envs: int = ROLLOUT_ENVS,
    seed: int = DEFAULT_SEED,
    max_episode_steps: int = EPISODE_STEPS,
    progress: bool = True,
) -> list[Episode]:
    """Roll ``act`` out in ``n_envs`` envs (env ``i`` seeded ``seed + i``) until whole episodes
    hold at least ``n_transitions`` transitions."""
    from tqdm.auto import tqdm

    factory = partial(gym.make, env_id, max_episode_steps=max_episode_steps)
    envs = SyncVectorEnv([factory] * n_envs, autoreset_mode=AutoresetMode.SAME_STEP)
    action_space = box(envs.single_action_space)
    obs_dim = box(envs.single_observation_space).shape[0]
    recorder = _EpisodeRecorder(n_envs, obs_dim, action_space.shape[0], max_episode_steps, seed)
    episodes: list[Episode] = []
    collected = 0
    obs, _ = envs.reset(seed=seed)
    recorder.start(obs)
    with tqdm(total=n_transitions, desc=f"rollout {env_id}", unit="step", disable=not progress) as bar:
        while collected < n_transitions:
            actions = np.clip(act(obs), action_space.low, action_space.high)
            obs, rewards, terminated, truncated, info = envs.step(actions)
            ended = terminated | truncated
            landed = obs.copy()
            if ended.any():
                landed[ended] = np.stack(info["final_obs"][ended])
            recorder.record(actions, rewards, terminated, truncated, landed)
            for i in np.flatnonzero(ended):
                episode = recorder.pop(int(i), obs[i])
                episodes.append(episode)
                collected += len(episode.actions)
                bar.update(len(episode.actions))
                if collected >= n_transitions:
                    break
    envs.close()
    return episodes


def _versions() -> dict[str, str]:
    found = {}
    for name in ("gymnasium", "mujoco", "minari", "torch", "stable-baselines3"):
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            pass
    return found


def write_medium(
    task: str,
    episodes: list[Episode],
    *,
    behaviour: dict[str, Any],
    rollout: dict[str, Any],
    root: str | Path | None = None,
) -> dict[str, Any]:
    """Write ``episodes`` as ``adpo_bench/<task>/medium-v0`` with the provenance of how they were made."""
    env_id = ENV_IDS[task]
    env = gym.make(env_id)
    obs_dim, act_dim = box(env.observation_space).shape[0], box(env.action_space).shape[0]
    env.close()
    returns = np.array([ep.rewards.sum() for ep in episodes])
    lengths = np.array([len(ep.actions) for ep in episodes])
    data_stats = {
        "n_episodes": len(episodes),
        "total_steps": int(lengths.sum()),
        "mean_return": float(returns.mean()),
        "std_return": float(returns.std()),
        "min_return": float(returns.min()),
        "max_return": float(returns.max()),
        "mean_episode_length": float(lengths.mean()),
        "terminated_episodes": int(sum(bool(ep.terminations[-1]) for ep in episodes)),
    }
    score_min, score_max = D4RL_SCORES[task]
    algorithm = f"stable-baselines3 {behaviour.get('algorithm', 'SAC')}"
    return write_dataset(
        DATASET_IDS[task],
        episodes,
        observation_space=gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32),
        action_space=gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32),
        env=env_id,
        description=(
            f"Medium data for {env_id}: stochastic rollouts of a {algorithm} policy whose training stopped "
            f"at an evaluation return of {behaviour.get('eval_return')} (target {behaviour.get('target_return')}), "
            "as D4RL's medium data sets were made; see adpo_bench.json for the provenance."
        ),
        algorithm_name=f"{algorithm} (training stopped at a medium return)",
        provenance={
            "maker": f"{task}-medium",
            "task": task,
            "env_id": env_id,
            "behaviour": behaviour,
            "rollout": rollout,
            "data": data_stats,
            "versions": _versions(),
        },
        ref_min_score=score_min,
        ref_max_score=score_max,
        root=root,
    )


def make_medium(
    task: str,
    root: str | Path | None = None,
    *,
    n_transitions: int = N_TRANSITIONS,
    seed: int | None = None,
    n_envs: int = ROLLOUT_ENVS,
    max_train_steps: int = DEFAULT_MAX_STEPS,
    progress: bool = True,
) -> dict[str, Any]:
    """Train (or reuse) the behaviour policy of ``task`` (from ``seed``, default the task's
    :func:`behaviour_seed`), roll it out from ``seed + 1`` and write the data set."""
    if task not in ENV_IDS:
        raise ValueError(f"no medium data set for task {task!r}; known: {sorted(ENV_IDS)}")
    seed = behaviour_seed(task) if seed is None else seed
    train_behaviour(task, root, seed=seed, max_steps=max_train_steps, progress=progress)
    model, info = load_policy(task, root)
    import torch

    rollout_seed = seed + 1
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    started = time.monotonic()
    try:
        with torch.random.fork_rng():
            torch.manual_seed(rollout_seed)  # the policy's action samples
            episodes = collect_episodes(
                ENV_IDS[task],
                lambda obs: model.predict(obs, deterministic=False)[0],
                n_transitions,
                n_envs=n_envs,
                seed=rollout_seed,
                progress=progress,
            )
    finally:
        torch.set_num_threads(previous_threads)
    rollout = {
        "seed": rollout_seed,
        "n_envs": n_envs,
        "n_transitions": n_transitions,
        "actions": "stochastic (policy samples)",
        "wall_s": round(time.monotonic() - started, 1),
    }
    return write_medium(task, episodes, behaviour=info.to_dict(), rollout=rollout, root=root)


def load_remote_medium(task: str, root: str | Path | None = None) -> Transitions:
    """Minari's ``mujoco/<task>/medium-v0``, downloaded if not yet local (raises DatasetError offline)."""
    if task not in REMOTE_IDS:
        raise ValueError(f"no remote medium data set for task {task!r}; known: {sorted(REMOTE_IDS)}")
    return load_transitions(REMOTE_IDS[task], root=root, download=True)
