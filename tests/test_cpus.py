"""Each cell's torch threads: its share of the available cores, kept across a resume."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import torch

from adpo_bench import cpus
from adpo_bench.algorithms.dppo import DPPO
from adpo_bench.cpus import allowed_cores, available_cores, rollout_threads, threads_per_cell
from adpo_bench.executors.local import LocalExecutor
from adpo_bench.harness.run_cell import run_cell

from .helpers import TINY_SUITE, kill_mid_run, tiny_cell, without_timing


def test_available_cores_lie_within_the_affinity_mask():
    assert 1 <= available_cores() <= allowed_cores() <= len(os.sched_getaffinity(0))


@pytest.mark.parametrize(("busy", "available"), [(0.0, 4), (0.6, 3), (1.5, 2), (3.9, 1), (12.0, 1)])
def test_cores_that_other_jobs_keep_busy_are_not_available(
    monkeypatch: pytest.MonkeyPatch, busy: float, available: int
):
    monkeypatch.setattr("adpo_bench.cpus.allowed_cores", lambda: 4)
    monkeypatch.setattr("adpo_bench.cpus.busy_cores", lambda: busy)
    assert available_cores() == available
    # without /proc/stat the load average stands in
    monkeypatch.setattr("adpo_bench.cpus.busy_cores", lambda: None)
    monkeypatch.setattr(os, "getloadavg", lambda: (busy, busy, busy))
    assert available_cores() == available


def test_busy_cores_are_the_cpus_busy_fractions_over_the_interval(monkeypatch: pytest.MonkeyPatch):
    # CPU 0: 100 ticks, 25 idle (busy 0.75); CPU 1: 200 ticks, 190 idle or in iowait (0.05); CPU 2 not ours
    samples = iter(
        [
            "cpu  9 9 9 9 9 9 9 9 0 0\ncpu0 10 0 10 40 0 0 0 0 0 0\ncpu1 10 0 0 100 0 0 0 0\ncpu2 0 0 0 0 0 0 0 0\n",
            "cpu  9 9 9 9 9 9 9 9 0 0\ncpu0 60 0 35 65 0 0 0 0 5 0\ncpu1 15 0 5 250 40 0 0 0\ncpu2 0 0 0 0 0 0 0 0\n",
        ]
    )
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1})
    monkeypatch.setattr(Path, "read_text", lambda self, *a, **k: next(samples))
    assert cpus.busy_cores(interval_s=0.0) == pytest.approx(0.75 + 0.05)


@pytest.mark.parametrize(("workers", "cores", "threads"), [(1, 2, 2), (2, 2, 1), (3, 2, 1), (2, 16, 8), (1, 1, 1)])
def test_cells_share_the_cores(workers: int, cores: int, threads: int):
    assert threads_per_cell(workers, cores=cores) == threads


def test_an_env_worker_takes_one_of_the_cells_threads_during_the_rollout():
    assert [rollout_threads(t, 1) for t in (1, 2, 8)] == [1, 1, 7]
    assert [rollout_threads(t, 0) for t in (1, 2, 8)] == [1, 2, 8]


def test_the_local_executor_splits_the_cores_unless_told(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr("adpo_bench.cpus.available_cores", lambda: 8)
    assert LocalExecutor(workers=2).threads == 4
    assert LocalExecutor(workers=1).threads == 8
    assert LocalExecutor(workers=2, threads=1).threads == 1


def test_a_cell_with_an_env_worker_samples_on_one_thread_fewer_and_updates_on_all(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    text = TINY_SUITE.replace("[budget]", "[execution]\nenv_workers = 1\n\n[budget]")
    _, cell_dir = tiny_cell(tmp_path, n_iterations=2, text=text)
    seen: dict[str, set[int]] = {"act": set(), "update": set()}
    act, update = DPPO.act, DPPO.update

    def counted(name: str, method: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(self: DPPO, *args: Any, **kwargs: Any) -> Any:
            seen[name].add(torch.get_num_threads())
            return method(self, *args, **kwargs)

        return wrapper

    monkeypatch.setattr(DPPO, "act", counted("act", act))
    monkeypatch.setattr(DPPO, "update", counted("update", update))
    before = torch.get_num_threads()
    try:
        run_cell(cell_dir, threads=2)
    finally:
        torch.set_num_threads(before)
    assert seen == {"act": {1}, "update": {2}}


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
