"""Env-steps/s of the chunked Hopper env, SyncVectorEnv vs AsyncVectorEnv, random chunks.

    python benchmarks/bench_mujoco_envs.py            # the table
    pytest benchmarks/bench_mujoco_envs.py            # the same through pytest-benchmark

The table gives wall-clock env-steps/s and env-steps per CPU-second (this process plus the async
workers, read from /proc), which stays comparable when other jobs share the cores.
"""

from __future__ import annotations

import os
import time

import gymnasium as gym
import numpy as np
import pytest

from adpo_bench.tasks.base import Normalization
from adpo_bench.tasks.mujoco import ENV_IDS, MujocoVectorEnv, Vectorization

ENV_STEPS = 20_000
CONFIGS: list[tuple[Vectorization, int]] = [("sync", 8), ("async", 8), ("sync", 40), ("async", 40)]


def hopper_normalization() -> Normalization:
    return Normalization(np.full(11, -10.0), np.full(11, 10.0), np.full(3, -1.0), np.full(3, 1.0))


def run_chunks(env: MujocoVectorEnv, env_steps: int, rng: np.random.Generator) -> int:
    """Step random chunks until ``env_steps`` env steps have run; returns the exact count."""
    done = 0
    while done < env_steps:
        chunk = rng.uniform(-1.0, 1.0, (env.num_envs, env.act_steps, env.act_dim))
        done += int(env.step(chunk)[4]["env_steps"].sum())
    return done


def cpu_seconds(pids: list[int]) -> float:
    """User + system CPU time of this process and of ``pids`` (Linux)."""
    own = os.times()
    total = own.user + own.system
    for pid in pids:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def measure(vectorization: Vectorization, n_envs: int, env_steps: int = ENV_STEPS) -> tuple[float, float]:
    """(env-steps per wall second, env-steps per CPU second)."""
    env = MujocoVectorEnv(ENV_IDS["hopper"], n_envs, 0, hopper_normalization(), vectorization=vectorization)
    workers = [p.pid for p in getattr(env._vec, "processes", [])]
    try:
        env.reset()
        rng = np.random.default_rng(0)
        run_chunks(env, 1_000, rng)
        start, cpu_start = time.perf_counter(), cpu_seconds(workers)
        done = run_chunks(env, env_steps, rng)
        return done / (time.perf_counter() - start), done / (cpu_seconds(workers) - cpu_start)
    finally:
        env.close()


def measure_plain(n_envs: int, env_steps: int = ENV_STEPS) -> tuple[float, float]:
    """The same envs without the chunking wrapper (one action per vector step), for reference."""
    env = gym.vector.SyncVectorEnv(
        [lambda: gym.make(ENV_IDS["hopper"])] * n_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
    )
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (env_steps // n_envs, n_envs, 3)).astype(np.float32)
    start, cpu_start = time.perf_counter(), cpu_seconds([])
    for action in actions:
        env.step(action)
    elapsed, cpu = time.perf_counter() - start, cpu_seconds([]) - cpu_start
    env.close()
    return len(actions) * n_envs / elapsed, len(actions) * n_envs / cpu


@pytest.mark.parametrize(("vectorization", "n_envs"), CONFIGS)
def test_hopper_chunked_throughput(benchmark, vectorization: Vectorization, n_envs: int) -> None:
    env = MujocoVectorEnv(ENV_IDS["hopper"], n_envs, 0, hopper_normalization(), vectorization=vectorization)
    env.reset()
    rng = np.random.default_rng(0)
    try:
        done = benchmark.pedantic(run_chunks, args=(env, 5_000, rng), rounds=3, warmup_rounds=1)
        benchmark.extra_info["env_steps_per_round"] = done
    finally:
        env.close()


if __name__ == "__main__":
    print("                      env-steps/s   per CPU-s")
    rows = [(f"chunked {v:5s} n={n:2d}", measure(v, n)) for v, n in CONFIGS]
    rows += [(f"plain   sync  n={n:2d}", measure_plain(n)) for n in (8, 40)]
    for label, (wall, cpu) in rows:
        print(f"{label}   {wall:9.0f}   {cpu:9.0f}")
