"""Pendulum demonstrations from a scripted swing-up controller, written as a Minari data set.

The controller pumps energy into the swing (torque along θ̇ in proportion to the energy still
missing to stand upright) and, once near the top, holds the pendulum there with a PD law. The
**expert** does both at full strength; the **medium** demonstrator, which the data set and the
shipped checkpoint come from, pumps with a per-episode gain of 5–20 % of the expert's, holds with
20–40 % of its PD gains, and adds N(0, 0.5) torque noise: it swings up late and cannot keep the
pendulum still at the top, leaving RL fine-tuning a clear way up.

``python -m adpo_bench_pendulum.demos`` (or :func:`make_pendulum_medium`) writes the data set into
adpo_bench's data root (``$ADPO_BENCH_DATA``); then ``adpo-bench pretrain pendulum`` clones it.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from adpo_bench.datasets.minari_io import Episode, write_dataset
from adpo_bench_pendulum.task import ACT_DIM, DATASET_ID, ENV_ID, EPISODE_STEPS, EXPERT_RETURN, OBS_DIM, RANDOM_RETURN

MAX_TORQUE = 2.0
UPRIGHT_ENERGY = 15.0  # θ̈ = 15 sin θ + 3u, so E = θ̇²/2 + 15 cos θ is 15 at rest upright


def controller(obs: NDArray[Any], pump_gain: NDArray[Any], hold_gain: NDArray[Any]) -> NDArray[np.float64]:
    """Torques for raw observations (n, 3): energy pumping far from the top, PD near it."""
    cos, sin, speed = obs[:, 0], obs[:, 1], obs[:, 2]
    angle = np.arctan2(sin, cos)
    energy = 0.5 * speed**2 + UPRIGHT_ENERGY * cos
    pump = pump_gain * (UPRIGHT_ENERGY - energy) * np.sign(speed + 1e-6)
    hold = -hold_gain * (10.0 * angle + 2.0 * speed)
    near_top = (cos > 0.85) & (np.abs(speed) < 4.0)
    return np.clip(np.where(near_top, hold, pump), -MAX_TORQUE, MAX_TORQUE)


def rollout(
    n_episodes: int, seed: int, *, medium: bool
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float64]]:
    """(observations (E, T + 1, 3), actions (E, T, 1), rewards (E, T)) of the expert or medium demonstrator."""
    rng = np.random.default_rng(seed)
    envs = gym.vector.SyncVectorEnv([lambda: gym.make(ENV_ID, max_episode_steps=EPISODE_STEPS)] * n_episodes)
    obs, _ = envs.reset(seed=seed)
    if medium:
        pump, hold, noise = rng.uniform(0.05, 0.2, n_episodes), rng.uniform(0.2, 0.4, n_episodes), 0.5
    else:
        pump, hold, noise = np.ones(n_episodes), np.ones(n_episodes), 0.0
    observations, actions, rewards = [obs], [], []
    for _ in range(EPISODE_STEPS):
        torque = controller(obs, pump, hold) + rng.normal(0.0, noise, n_episodes)
        action = np.clip(torque, -MAX_TORQUE, MAX_TORQUE)[:, None].astype(np.float32)
        obs, reward, _, _, _ = envs.step(action)
        actions.append(action)
        rewards.append(reward)
        observations.append(obs)  # the 200th step's observation is the episode's last (the reset comes a step later)
    envs.close()
    return (
        np.stack(observations, axis=1).astype(np.float32),
        np.stack(actions, axis=1),
        np.stack(rewards, axis=1).astype(np.float64),
    )


def random_return(n_episodes: int = 1000, seed: int = 0) -> float:
    """The mean return of uniformly random torques (the score's 0)."""
    rng = np.random.default_rng(seed)
    envs = gym.vector.SyncVectorEnv([lambda: gym.make(ENV_ID, max_episode_steps=EPISODE_STEPS)] * n_episodes)
    envs.reset(seed=seed)
    total = np.zeros(n_episodes)
    for _ in range(EPISODE_STEPS):
        _, reward, _, _, _ = envs.step(rng.uniform(-MAX_TORQUE, MAX_TORQUE, (n_episodes, ACT_DIM)).astype(np.float32))
        total += reward
    envs.close()
    return float(total.mean())


def make_pendulum_medium(root: str | Path | None = None, *, n_episodes: int = 300, seed: int = 2024) -> dict[str, Any]:
    observations, actions, rewards = rollout(n_episodes, seed, medium=True)
    episodes = [
        Episode(
            observations=observations[i],
            actions=actions[i],
            rewards=rewards[i],
            terminations=np.zeros(EPISODE_STEPS, dtype=bool),
            truncations=np.arange(EPISODE_STEPS) == EPISODE_STEPS - 1,
            seed=seed + i,
        )
        for i in range(n_episodes)
    ]
    return write_dataset(
        DATASET_ID,
        episodes,
        observation_space=gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32),
        action_space=gym.spaces.Box(-MAX_TORQUE, MAX_TORQUE, (ACT_DIM,), np.float32),
        description="Medium Pendulum-v1 swing-up demonstrations: energy pumping at 5-20% of the expert's gain, "
        "PD hold at 20-40% of its gains, N(0, 0.5) torque noise.",
        algorithm_name="scripted medium swing-up controller (adpo_bench_pendulum.demos)",
        provenance={"maker": "pendulum-medium", "n_episodes": n_episodes, "seed": seed},
        ref_min_score=RANDOM_RETURN,
        ref_max_score=EXPERT_RETURN,
        root=root,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description="write the pendulum medium demonstrations as a Minari data set")
    parser.add_argument("--root", help="data root (default $ADPO_BENCH_DATA or ~/.cache/adpo_bench/datasets)")
    parser.add_argument("--episodes", type=int, default=300)
    args = parser.parse_args()
    manifest = make_pendulum_medium(args.root, n_episodes=args.episodes)
    print(f"{manifest['dataset_id']}: {manifest['total_episodes']} episodes, sha256 {manifest['sha256']}")


if __name__ == "__main__":
    main()
