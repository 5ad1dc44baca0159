"""The Fetch tasks' demonstrations: ``adpo-bench data make fetch-push-expert`` (and ``fetch-pick-and-place-expert``).

Attempt ``k`` is one 50-step episode of the task's scripted expert
(:mod:`adpo_bench.datasets.fetch_experts`) from the env reset with seed ``seed + k``, its operator
drawn from a generator seeded ``(seed, k)``; as with the robomimic demonstrations, only the
successful attempts are kept. Observations are the flattened raw 28-vector of
:mod:`adpo_bench.tasks.fetch`, actions the env's raw 4-vector; the data set is written in
Minari's format (about a minute on one core), a function of its seed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from adpo_bench.datasets.fetch_experts import EXPERTS, rollout_episode
from adpo_bench.datasets.minari_io import Episode, write_dataset
from adpo_bench.tasks import fetch

SEED = 31_337
N_DEMOS = 400
MAX_FAILED_FRACTION = 0.5


def dataset_id(task: str) -> str:
    return f"adpo_bench/{task}/expert-v0"


def attempt(task: str, env: gym.Env, index: int, seed: int) -> Episode | None:
    episode = rollout_episode(env, EXPERTS[task](np.random.default_rng((seed, index))), seed + index)
    if not episode.success:
        return None
    steps = len(episode.actions)
    return Episode(
        observations=np.asarray(episode.observations, dtype=np.float32),
        actions=np.asarray(episode.actions, dtype=np.float32),
        rewards=np.asarray(episode.rewards, dtype=np.float64),
        terminations=np.zeros(steps, dtype=bool),
        truncations=np.arange(steps) == steps - 1,
        seed=seed + index,
    )


def make_expert_demonstrations(
    task: str, root: str | Path | None = None, *, n_demos: int = N_DEMOS, seed: int = SEED, progress: bool = True
) -> dict[str, Any]:
    """Collect ``n_demos`` successful expert episodes of ``task`` and write them as a Minari data set."""
    env = fetch.make_raw_env(task)
    episodes: list[Episode] = []
    attempts = 0
    with tqdm(total=n_demos, desc=f"{task} demonstrations", unit="demo", disable=not progress) as bar:
        while len(episodes) < n_demos:
            episode = attempt(task, env, attempts, seed)
            attempts += 1
            if episode is not None:
                episodes.append(episode)
                bar.update(1)
            failed = attempts - len(episodes)
            if attempts >= 20 and failed > MAX_FAILED_FRACTION * attempts:
                raise RuntimeError(f"the {task} expert fails {failed} of {attempts} attempts")
    env.close()
    box = gym.spaces.Box(-np.inf, np.inf, (fetch.OBS_DIM,), np.float32)
    return write_dataset(
        dataset_id(task),
        episodes,
        observation_space=box,
        action_space=gym.spaces.Box(-1.0, 1.0, (fetch.ACT_DIM,), np.float32),
        description=f"Successful episodes of the scripted {task} expert on {fetch.ENV_IDS[task]}, observation "
        "and desired goal flattened (28 numbers: adpo_bench.tasks.fetch.OBS_LAYOUT).",
        algorithm_name=f"scripted expert ({EXPERTS[task].__module__}.{EXPERTS[task].__name__})",
        provenance={
            "maker": f"{task}-expert",
            "command": f"adpo-bench data make {task}-expert",
            "seed": seed,
            "n_demos": n_demos,
            "attempts": attempts,
            "expert_success_rate": len(episodes) / attempts,
        },
        root=root,
    )
