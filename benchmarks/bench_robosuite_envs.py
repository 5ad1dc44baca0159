"""Env-steps/s of the chunked robomimic envs in the layouts the harness can use, random chunks.

    python benchmarks/bench_robosuite_envs.py [lift|can|square]    # the table (about 2 minutes)
    pytest benchmarks/bench_robosuite_envs.py                       # the same through pytest-benchmark

Layouts, all with ``N_ENVS`` envs: Gymnasium's ``SyncVectorEnv`` in this process (what a cell
uses by default), ``AsyncVectorEnv`` (one process per env), and the harness's own env workers
(``[execution] env_workers = 1``, ``[budget] env_groups = k``: k processes, each a sync vector env
of ``N_ENVS / k`` envs, stepped at the same time). The table gives wall-clock env-steps/s and
env-steps per CPU-second of all processes involved, which stays comparable on a loaded box.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from bench_mujoco_envs import cpu_seconds

from adpo_bench import registry
from adpo_bench.harness.rollout import EnvPool
from adpo_bench.tasks.base import Normalization
from adpo_bench.tasks.robomimic import ACT_DIM, ACT_STEPS, RobomimicVectorEnv
from adpo_bench.tasks.robosuite_sim import LAYOUTS

N_ENVS = 10
CHUNKS = 15  # per env and measurement: 10 envs x 15 chunks x 4 = 600 env steps


def identity(task: str) -> Normalization:
    return Normalization.identity(LAYOUTS[task].obs_dim, ACT_DIM)


def _chunks(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, (n, ACT_STEPS, ACT_DIM)).astype(np.float32)


def vector_env_runner(task: str, vectorization: Any, n_envs: int) -> tuple[Callable[[], int], Callable[[], None], list]:
    env = RobomimicVectorEnv(task, n_envs, 0, identity(task), vectorization=vectorization)
    env.reset()
    rng = np.random.default_rng(0)

    def run() -> int:
        done = 0
        for _ in range(CHUNKS):
            done += int(env.step(_chunks(rng, n_envs))[4]["env_steps"].sum())
        return done

    return run, env.close, [p.pid for p in getattr(env._vec, "processes", [])]


def worker_groups_runner(task: str, groups: int, n_envs: int) -> tuple[Callable[[], int], Callable[[], None], list]:
    pool = EnvPool(registry.tasks.get(task).make_env, n_envs, identity(task), n_groups=groups, workers=True)
    pool.reset(0)
    rng = np.random.default_rng(0)
    per_group = n_envs // groups

    def run() -> int:
        done = 0
        for _ in range(CHUNKS):
            for group in pool.groups:
                group.step_async(_chunks(rng, per_group))
            done += sum(int(group.step_wait()[4]["env_steps"].sum()) for group in pool.groups)
        return done

    return run, pool.close, [g._process.pid for g in pool.groups]  # type: ignore[union-attr]


LAYOUT_NAMES = ["sync", "async", "workers-2"]


def runner(task: str, layout: str, n_envs: int = N_ENVS) -> tuple[Callable[[], int], Callable[[], None], list]:
    if layout.startswith("workers-"):
        return worker_groups_runner(task, int(layout.split("-")[1]), n_envs)
    return vector_env_runner(task, layout, n_envs)


def measure(task: str, layout: str, n_envs: int = N_ENVS) -> tuple[float, float]:
    run, close, pids = runner(task, layout, n_envs)
    try:
        run()  # warm-up: JIT, caches
        start, cpu_start = time.perf_counter(), cpu_seconds(pids)
        done = run()
        return done / (time.perf_counter() - start), done / (cpu_seconds(pids) - cpu_start)
    finally:
        close()


@pytest.mark.parametrize("layout", LAYOUT_NAMES)
def test_lift_layout_throughput(benchmark: Any, layout: str) -> None:
    run, close, _ = runner("lift", layout)
    try:
        done = benchmark.pedantic(run, rounds=2, warmup_rounds=1)
        benchmark.extra_info["env_steps_per_round"] = done
    finally:
        close()


if __name__ == "__main__":
    task = sys.argv[1] if len(sys.argv) > 1 else "lift"
    print(f"{task}, {N_ENVS} envs          env-steps/s   per CPU-s")
    rows = [("sync  n=1", measure(task, "sync", 1))]
    rows += [(f"{layout:<12s}", measure(task, layout)) for layout in LAYOUT_NAMES]
    for label, (wall, cpu) in rows:
        print(f"{label:<22s}   {wall:9.0f}   {cpu:9.0f}")
