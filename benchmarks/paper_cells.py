"""The `paper` suite's cells as the benchmarks use them: built by the harness's own CellRunner.

``ADPO_BENCH_SCALE=small`` shrinks a cell (8 envs × 50 chunk steps, batches of at most 256, replay
buffers of at most 200 vector steps or transitions) so that a benchmark file can be checked in
seconds; the default, ``paper``, keeps the study's sizes.
``ADPO_BENCH_DEVICE=cuda`` runs the cells on a GPU (the suite's ``[execution] device``).
"""

from __future__ import annotations

import copy
import dataclasses
import os
from pathlib import Path

import torch

from adpo_bench.algorithms.base import Transition
from adpo_bench.algorithms.replay import ReplayAlgorithm
from adpo_bench.harness.plan import Cell, plan, select
from adpo_bench.harness.run_cell import CellRunner, prepare_cell
from adpo_bench.harness.suite import load_suite
from adpo_bench.store.layout import ResultStore

SCALE = os.environ.get("ADPO_BENCH_SCALE", "paper")
DEVICE = os.environ.get("ADPO_BENCH_DEVICE", "cpu")
SMALL_BUDGET = {"n_envs": 8, "n_steps": 50, "n_eval_envs": 8}
SMALL_CAPS = {"batch_size": 256, "logprob_batch_size": 256, "buffer_size": 200}


def paper_cell(
    algorithm: str, task: str = "hopper", arm: str = "adamw", scale: str = SCALE, device: str = DEVICE
) -> Cell:
    """Seed 0 of the `paper` suite's (algorithm, arm, task) cell on ``device``, shrunk where ``scale`` is "small"."""
    if scale not in ("paper", "small"):
        raise ValueError(f"ADPO_BENCH_SCALE must be 'paper' or 'small', got {scale!r}")
    (cell,) = select(plan(load_suite("paper")), algorithms=[algorithm], arms=[arm], tasks=[task], seeds=[0])
    cell = dataclasses.replace(cell, execution={**cell.execution, "device": device})
    if scale == "paper":
        return cell
    config = copy.deepcopy(cell.config)
    config["budget"].update(SMALL_BUDGET)
    params = config["algorithm"]["params"]
    params.update({key: min(params[key], cap) for key, cap in SMALL_CAPS.items() if key in params})
    return dataclasses.replace(cell, config=config)


def cell_runner(cell: Cell, folder: Path, threads: int | None = None) -> CellRunner:
    """The harness's runner of ``cell`` (algorithm, optimizers, train and eval envs), stored under ``folder``;
    ``threads`` None: the harness's default."""
    cell_dir = ResultStore(folder).cell_dir(cell.suite, cell.relpath)
    prepare_cell(cell_dir, cell)
    return CellRunner(cell, cell_dir, threads=threads)


def fill_buffer(algo: ReplayAlgorithm) -> None:
    """Fill the replay buffer to capacity through ``observe``: random observations chained into episodes
    that never end, random actions in [-1, 1], random rewards. (Its tensors are allocated and zeroed,
    so resident, when it is built; a full buffer makes the updates run as they do late in a cell.)"""
    buffer = algo.buffer
    obs_shape, action_shape = buffer.data["obs"].shape[1:], buffer.data["actions"].shape[1:]
    device = buffer.data["obs"].device
    never = torch.zeros(buffer.n_envs, dtype=torch.bool, device=device)
    obs = torch.randn(obs_shape, device=device)
    for _ in range(buffer.capacity):
        next_obs = torch.randn(obs_shape, device=device)
        actions = torch.rand(action_shape, device=device) * 2 - 1
        algo.observe(Transition(obs, actions, torch.randn(buffer.n_envs, device=device), never, never, next_obs))
        obs = next_obs
