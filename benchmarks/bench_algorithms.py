"""One paper-scale training iteration of each of the six algorithms on Hopper, AdamW against ADAPG,
and the optimizer step's share of it.

Each test takes seed 0 of the `paper` suite's Hopper cell for its (algorithm, arm), as planned from
paper.toml (the algorithm's params, the budget, the arm's optimizer for each role), builds it with
the harness's CellRunner and times one iteration as ``CellRunner.run`` runs it: ``collect`` of
``n_steps`` vector steps of ``n_envs`` envs, then ``update(iteration)``. The iteration index is the
algorithm's ``n_critic_warmup_itr``, the first in which the actor steps (4 for DIPO, IDQL, DQL and
QSM, 0 for DPPO and DAWR), so that the actor's grad steps are in it. A replay algorithm's buffer is
first filled to capacity with random vector steps, as it is after the first 10 (DAWR) to 50 (the
others) of a run's 900 iterations: DAWR's update runs its TD(λ) over the whole buffer, so its cost grows
with the fill. Step hooks on every optimizer, DIPO's per-grad-step action optimizers included, sum
the seconds inside ``step``. ``extra_info`` holds rollout_s, update_s, optimizer_step_s (also by
role), optimizer_share (of the iteration), optimizer_share_of_update, optimizer_steps and the
update's grad-step counts. One round each, on one torch thread; no checkpoint.

``test_evaluation`` times one evaluation of the same cell as the cell runs it before its first
iteration: the pre-trained policy through the algorithm's ``act``, a full episode on each of the
suite's eval envs (IDQL scoring its candidates with its fresh critic). The cost model of `paper`
counts 101 of them per cell; a fine-tuned policy's episodes are about as long where it stays near
the pre-trained one. (Timed after an iteration instead, a replay method's actor would have stepped
on the random buffer and fall within a few steps.)

    pytest benchmarks/bench_algorithms.py --benchmark-group-by=group --benchmark-columns=mean
    pytest benchmarks/bench_algorithms.py -k test_evaluation   # the evaluations only (minutes)
    ADPO_BENCH_SCALE=small pytest benchmarks/bench_algorithms.py   # a check's size (benchmarks/paper_cells.py)

The paper scale takes as long as the study's iterations do (the README's table: 58 s for DPPO and
752 s for DIPO on one core), each test once; ``-k dppo`` and the like select. ``small`` only checks
that everything runs.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
import torch
from paper_cells import SCALE, cell_runner, fill_buffer, paper_cell
from torch.optim.optimizer import register_optimizer_step_post_hook, register_optimizer_step_pre_hook

from adpo_bench.algorithms.base import Algorithm
from adpo_bench.algorithms.replay import ReplayAlgorithm
from adpo_bench.harness.run_cell import Progress, iteration_seed
from adpo_bench.harness.suite import load_suite

SUITE = load_suite("paper")


class StepTimer:
    """Seconds inside ``step`` of every optimizer, by the role ``algo`` holds it under ("transient" for
    the ones it makes per update and drops, as DIPO's action optimizers)."""

    def __init__(self, algo: Algorithm) -> None:
        self._roles = {id(o): role for role, o in algo.optimizers.items()}
        self.seconds: dict[str, float] = {}
        self.steps = 0
        self._start = 0.0

    def _pre(self, optimizer: torch.optim.Optimizer, args: Any, kwargs: Any) -> None:
        self._start = time.perf_counter()

    def _post(self, optimizer: torch.optim.Optimizer, args: Any, kwargs: Any) -> None:
        role = self._roles.get(id(optimizer), "transient")
        self.seconds[role] = self.seconds.get(role, 0.0) + time.perf_counter() - self._start
        self.steps += 1

    @contextmanager
    def hooked(self) -> Iterator[StepTimer]:
        handles = [register_optimizer_step_pre_hook(self._pre), register_optimizer_step_post_hook(self._post)]
        try:
            yield self
        finally:
            for handle in handles:
                handle.remove()


@pytest.mark.parametrize("arm", SUITE.arms)
@pytest.mark.parametrize("algorithm", SUITE.algorithms)
def test_iteration(benchmark, tmp_path: Path, algorithm: str, arm: str) -> None:
    cell = paper_cell(algorithm, arm=arm)
    runner = cell_runner(cell, tmp_path, threads=1)
    torch.set_num_threads(runner.threads)
    algo = runner.algo
    benchmark.group = f"iteration-{algorithm}-{SCALE}"
    times: dict[str, float] = {}
    metrics: dict[str, float] = {}
    iteration = algo.config.n_critic_warmup_itr

    def one_iteration() -> None:
        t0 = time.perf_counter()
        runner.train_envs.collect(algo, runner.budget["n_steps"])
        t1 = time.perf_counter()
        metrics.update(algo.update(iteration))
        times.update(rollout_s=t1 - t0, update_s=time.perf_counter() - t1)

    try:
        if isinstance(algo, ReplayAlgorithm):
            fill_buffer(algo)
        runner.train_envs.reset(iteration_seed(cell.seed, 0))
        timer = StepTimer(algo)
        with timer.hooked():
            benchmark.pedantic(one_iteration, rounds=1, iterations=1)
    finally:
        runner.close()
    step_s = sum(timer.seconds.values())
    total_s = times["rollout_s"] + times["update_s"]
    benchmark.extra_info.update(
        times,
        optimizer_step_s=step_s,
        optimizer_step_s_by_role=timer.seconds,
        optimizer_share=step_s / total_s,
        optimizer_share_of_update=step_s / times["update_s"],
        optimizer_steps=timer.steps,
        iteration=iteration,
        **{k: int(v) for k, v in metrics.items() if k.endswith("grad_steps")},
    )
    assert timer.steps > 0


@pytest.mark.parametrize("arm", SUITE.arms)
@pytest.mark.parametrize("algorithm", SUITE.algorithms)
def test_evaluation(benchmark, tmp_path: Path, algorithm: str, arm: str) -> None:
    runner = cell_runner(paper_cell(algorithm, arm=arm), tmp_path, threads=1)
    torch.set_num_threads(runner.threads)
    benchmark.group = f"evaluation-{algorithm}-{SCALE}"
    record: dict[str, Any] = {}
    try:
        benchmark.pedantic(lambda: record.update(runner.evaluate(Progress(0))), rounds=1, iterations=1)
    finally:
        runner.close()
    benchmark.extra_info.update(episodes=record["n_episodes"], episode_length_mean=record["episode_length_mean"])
    assert record["n_episodes"] > 0
