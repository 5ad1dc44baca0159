"""Feedback while a suite runs: iteration rows reach disk as each iteration ends (and stay exact on
resume), the run's bar follows them across cells, and the watch reads only what was appended."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from adpo_bench.algorithms.dppo import DPPO
from adpo_bench.executors.base import Job, OnDone, Outcome
from adpo_bench.fileio import append_jsonl, write_jsonl
from adpo_bench.harness import driver
from adpo_bench.harness.plan import plan
from adpo_bench.harness.run_cell import run_cell
from adpo_bench.harness.suite import load_suite
from adpo_bench.harness.watch import IterationWatch, RowTail, Snapshot, WatchedCell, live_iteration
from adpo_bench.store.layout import CellDir, ResultStore

from .helpers import failing_update, tiny_cell, without_timing, write_suite


def test_each_iteration_row_is_on_disk_before_the_next_iteration_starts(tmp_path: Path, monkeypatch):
    _, cell_dir = tiny_cell(tmp_path, n_iterations=5)  # eval and checkpoint every 2 iterations
    on_disk: dict[int, list[int]] = {}
    original = DPPO.update

    def update(self, it: int):
        on_disk[it] = [r["iteration"] for r in cell_dir.iterations()]
        return original(self, it)

    monkeypatch.setattr(DPPO, "update", update)
    run_cell(cell_dir)
    # at iteration it (from 0) the it iterations before it are there, checkpoint or not
    assert on_disk == {it: list(range(1, it + 1)) for it in range(5)}
    assert [r["iteration"] for r in cell_dir.iterations()] == [1, 2, 3, 4, 5]


def test_rows_past_the_checkpoint_are_dropped_on_resume_and_the_run_stays_exact(tmp_path: Path):
    _, reference = tiny_cell(tmp_path / "ref", n_iterations=6)
    run_cell(reference)
    _, cell_dir = tiny_cell(tmp_path / "hurt", n_iterations=6)
    with failing_update(DPPO, 3, "stopped"), pytest.raises(FloatingPointError):
        run_cell(cell_dir)  # iterations 1-3 on disk, the checkpoint holds 1-2
    assert [r["iteration"] for r in cell_dir.iterations()] == [1, 2, 3]
    assert cell_dir.load_checkpoint()["iteration"] == 2
    assert [r["iteration"] for r in cell_dir.iterations()] == [1, 2]  # the row past it is dropped
    run_cell(cell_dir)
    assert [r["iteration"] for r in cell_dir.iterations()] == [1, 2, 3, 4, 5, 6]
    assert without_timing(cell_dir.iterations()) == without_timing(reference.iterations())
    assert without_timing(cell_dir.curve()) == without_timing(reference.curve())


def test_row_tail_reads_appends_waits_for_a_whole_line_and_starts_over_on_a_rewrite(tmp_path: Path):
    path = tmp_path / "iterations.jsonl"
    tail = RowTail(path)
    assert tail.poll() is None
    append_jsonl(path, [{"iteration": 1}, {"iteration": 2}])
    assert tail.poll() == {"iteration": 2}
    with open(path, "a") as fh:
        fh.write('{"iteration": 3')  # being written
    assert tail.poll() == {"iteration": 2}
    with open(path, "a") as fh:
        fh.write("}\n")
    assert tail.poll() == {"iteration": 3}
    write_jsonl(path, [{"iteration": 1}])  # a resume rewrites the file (atomically: a new file)
    assert tail.poll() == {"iteration": 1}
    path.unlink()
    assert tail.poll() is None


def test_the_watch_sums_iterations_over_cells_and_settles_what_the_executor_reports(tmp_path: Path):
    paths = [tmp_path / f"cell{i}.jsonl" for i in range(3)]
    append_jsonl(paths[2], [{"iteration": k} for k in (1, 2, 3)])  # partial from an earlier run
    seen: list[Snapshot] = []
    watch = IterationWatch([WatchedCell(str(p), p, 10) for p in paths], seen.append)
    assert watch.poll() == Snapshot(done=3, total=30, cells_settled=0, cells_running=0, cells=3)
    assert watch.started_with == 3
    append_jsonl(paths[0], [{"iteration": 1}, {"iteration": 2}])
    assert watch.poll() == Snapshot(done=5, total=30, cells_settled=0, cells_running=1, cells=3)
    watch.settle(str(paths[0]), completed=True)  # diverged or done: nothing left to run
    watch.settle(str(paths[2]), completed=False)  # failed after 3: its 7 iterations will not run
    assert watch.snapshot() == Snapshot(done=13, total=23, cells_settled=2, cells_running=0, cells=3)
    assert len(seen) == 4 and seen[-1] == watch.snapshot()  # every change, and only changes
    watch.poll()
    assert len(seen) == 4


def test_the_run_bar_counts_iterations_across_cells_as_they_reach_disk(tmp_path: Path, monkeypatch, capsys):
    """An executor that shares only the store: its cells append rows slowly; the bar follows them."""
    suite = load_suite(str(write_suite(tmp_path, n_iterations=3)))
    cells = plan(suite)  # 2 arms x 2 seeds x 3 iterations = 12
    monkeypatch.setattr(driver, "WATCH_INTERVAL", 0.02)

    class Slow:
        def run(self, jobs: list[Job], on_done: OnDone) -> None:
            for job in jobs:
                for iteration in (1, 2, 3):
                    append_jsonl(CellDir(job.path).iterations_jsonl, [{"iteration": iteration}])
                    time.sleep(0.25)
                on_done(job, Outcome(True))

    driver.run_suite(suite, ResultStore(tmp_path / "r"), cells, cells, Slow(), progress=True)
    shown = [int(n) for n in re.findall(r"(\d+)/12 \[", capsys.readouterr().err)]
    assert shown[0] == 0 and shown[-1] == 12
    assert {1, 2, 4, 5, 7} <= set(shown), shown  # ticks within cells, not one per cell
    assert shown == sorted(shown)


def test_live_iteration_speaks_of_the_last_rows():
    rows = [
        {"iteration": i, "rollout_s": 1.0, "update_s": 1.0, "env_steps_per_s": 100.0, "train_return_mean": r}
        for i, r in ((1, 5.0), (2, None))
    ]
    live = live_iteration(rows, 10)
    assert live is not None and (live.iteration, live.seconds_per_iteration, live.train_return) == (2, 2.0, 5.0)
    assert live.text() == "iteration 2/10, 2.0 s/it (100 env steps/s), training return 5.0, ~16 s of iterations left"
    assert live_iteration([], 10) is None
