"""Rollout throughput on Hopper with the shipped checkpoint and DPPO's sampler (K = 20, last 10 fine-tuned).

One pytest-benchmark group, side by side: the env alone (random chunks), the sampler alone, and
the harness's rollout with one in-process env group (the plain loop) or two groups stepped in
worker processes (env stepping overlapped with policy sampling). Each round is one DPPO rollout
of ``N_STEPS`` vector steps of ``N_ENVS`` envs; the ``extra_info`` column holds env-steps/s.

    pytest benchmarks/bench_rollout.py --benchmark-group-by=group --benchmark-columns=mean,rounds
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from adpo_bench import registry
from adpo_bench.algorithms.base import AlgorithmContext, Transition, build_config
from adpo_bench.algorithms.dppo import DPPO
from adpo_bench.checkpoints.io import load_checkpoint
from adpo_bench.harness.rollout import EnvPool
from adpo_bench.harness.run_cell import optimizer_factory
from adpo_bench.specs import TaskSpec
from adpo_bench.tasks.base import Normalization

N_ENVS, N_STEPS = 20, 50
ADAMW = {"optimizer": "adamw", "hyperparameters": {}}


class Sampler(DPPO):
    """DPPO acting as in a rollout, throwing the transitions away."""

    def observe(self, transition: Transition) -> None:
        pass


def _sampler() -> tuple[Sampler, TaskSpec, Normalization]:
    torch.set_num_threads(1)
    task = registry.tasks.get("hopper")
    policy, normalization = load_checkpoint(registry.checkpoints.get("hopper-medium-bc"), task)
    ctx = AlgorithmContext(
        task, policy, build_config(DPPO, {}), optimizer_factory({"actor": ADAMW, "critic": ADAMW}), N_ENVS, N_STEPS, 1
    )
    return Sampler(ctx), task, normalization


@pytest.mark.benchmark(group="hopper-rollout")
@pytest.mark.parametrize("layout", ["env-only", "sampler-only", "in-process", "2-workers"])
def test_rollout(benchmark, layout: str):
    algo, task, normalization = _sampler()
    steps = N_ENVS * N_STEPS * task.act_steps
    if layout == "sampler-only":
        obs = torch.zeros(N_ENVS, task.obs_dim)
        benchmark.pedantic(lambda: [algo.act(obs, deterministic=False) for _ in range(N_STEPS)], rounds=3)
    else:
        groups, workers = (2, True) if layout == "2-workers" else (1, False)
        pool = EnvPool(task.make_env, N_ENVS, normalization, n_groups=groups, workers=workers)
        pool.reset(0)
        try:
            if layout == "env-only":
                env = pool.groups[0].env  # type: ignore[union-attr]  # one in-process group here
                rng = np.random.default_rng(0)
                chunks = rng.uniform(-1, 1, (N_STEPS, N_ENVS, task.act_steps, task.act_dim))
                benchmark.pedantic(lambda: [env.step(c) for c in chunks], rounds=3)
            else:
                benchmark.pedantic(lambda: pool.collect(algo, N_STEPS), rounds=3, warmup_rounds=1)
        finally:
            pool.close()
    benchmark.extra_info["env_steps_per_s"] = round(steps / benchmark.stats.stats.mean)
