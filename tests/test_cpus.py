"""Each cell's torch threads: its share of the available cores, kept across a resume."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

from adpo_bench.cpus import available_cores, threads_per_cell
from adpo_bench.executors.base import Job
from adpo_bench.executors.local import LocalExecutor
from adpo_bench.harness.run_cell import run_cell

from .helpers import TINY_SUITE, kill_mid_run, tiny_cell, without_timing


def test_available_cores_lies_within_the_affinity_mask():
    assert 1 <= available_cores() <= len(os.sched_getaffinity(0))


@pytest.mark.parametrize(
    ("workers", "env_workers", "cores", "threads"),
    [(1, 0, 2, 2), (2, 0, 2, 1), (1, 1, 2, 1), (3, 0, 2, 1), (2, 0, 16, 8), (4, 1, 16, 3), (1, 0, 1, 1)],
)
def test_cells_share_the_cores(workers: int, env_workers: int, cores: int, threads: int):
    assert threads_per_cell(workers, env_workers, cores=cores) == threads


def test_the_local_executor_splits_the_cores_unless_told(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr("adpo_bench.cpus.available_cores", lambda: 8)
    _, plain = tiny_cell(tmp_path / "plain")
    with_workers = TINY_SUITE.replace("[budget]", "[execution]\nenv_workers = 1\n\n[budget]")
    _, env_workers = tiny_cell(tmp_path / "env-workers", text=with_workers)
    assert LocalExecutor(workers=2).threads_for(Job("a", plain.path)) == 4
    assert LocalExecutor(workers=2).threads_for(Job("b", env_workers.path)) == 3
    assert LocalExecutor(workers=1).threads_for(Job("a", plain.path)) == 8
    assert LocalExecutor(workers=2, threads=1).threads_for(Job("a", plain.path)) == 1


def test_a_resumed_cell_keeps_the_thread_count_it_started_with(tmp_path: Path, capfd: pytest.CaptureFixture[str]):
    _, reference = tiny_cell(tmp_path / "ref", n_iterations=8)
    assert run_cell(reference, threads=1)["torch_threads"] == 1

    _, cell_dir = tiny_cell(tmp_path / "killed", n_iterations=8)
    kill_mid_run(cell_dir)  # started with --threads 1
    before = torch.get_num_threads()
    try:
        summary = run_cell(cell_dir, threads=2)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    assert summary["torch_threads"] == 1
    assert "resuming with the 1 torch thread(s) it started with, not 2" in capfd.readouterr().err
    assert without_timing(cell_dir.iterations()) == without_timing(reference.iterations())
