"""Drive a suite: plan it, record the plan, prepare every selected cell, run the ones due."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from tqdm.auto import tqdm

from adpo_bench.checkpoints.io import load_checkpoint
from adpo_bench.executors.base import Executor, Job, Outcome
from adpo_bench.harness.plan import Cell, plan
from adpo_bench.harness.run_cell import prepare_cell
from adpo_bench.harness.suite import Suite, SuiteError
from adpo_bench.harness.watch import IterationWatch, Snapshot, WatchedCell
from adpo_bench.store.layout import DIVERGED, FAILED, FINISHED, RUNNING, CellDir, ResultStore

RUNNING_ELSEWHERE = "running elsewhere"
WATCH_INTERVAL = 2.0  # seconds between two looks at the running cells' iteration rows


@dataclass
class RunReport:
    planned: int = 0
    selected: int = 0
    skipped: Counter[str] = field(default_factory=Counter)  # by status; "running elsewhere" is not a failure
    succeeded: int = 0
    diverged: int = 0  # of the succeeded: finished as a recorded divergence
    failed: list[tuple[str, str]] = field(default_factory=list)


def plan_record(suite: Suite, cells: list[Cell]) -> dict[str, Any]:
    from adpo_bench import registry

    return {
        "suite": suite.name,
        "source": suite.source,
        "baseline": suite.baseline,
        "arms": suite.arms,
        "tasks": suite.tasks,
        "algorithms": suite.algorithms,
        "seeds": suite.seeds,
        "metrics": {t: registry.tasks.get(t).score_metric for t in suite.tasks},
        "sweep": suite.sweep,
        "verdicts": suite.verdicts,
        "cells": [
            {
                "cell_id": c.cell_id,
                "relpath": c.relpath,
                "algorithm": c.algorithm,
                "arm": c.arm,
                "task": c.task,
                "seed": c.seed,
            }
            for c in cells
        ],
    }


def verify_checkpoints(cells: list[Cell]) -> None:
    """Refuse to start when a task cannot run here (a missing extra), or a checkpoint the cells need
    is missing or not the planned file."""
    from adpo_bench import registry

    for task_name in sorted({c.task for c in cells}):
        reason = registry.tasks.get(task_name).missing()
        if reason is not None:
            raise SuiteError(f"task {task_name!r} cannot run here: {reason}")
    for name in sorted({c.config["checkpoint"]["name"] for c in cells}):
        spec = registry.checkpoints.get(name)
        task = registry.tasks.get(spec.task)
        load_checkpoint(spec, task)


def run_suite(
    suite: Suite,
    store: ResultStore,
    selected: list[Cell],
    all_cells: list[Cell],
    executor: Executor,
    *,
    rerun_failed: bool = False,
    rerun_done: bool = False,
    progress: bool = True,
    on_start: Callable[[], None] = lambda: None,
) -> RunReport:
    """Run the due cells of ``selected``; ``on_start`` is called once every check has passed, before the
    first cell starts."""
    report = RunReport(planned=len(all_cells), selected=len(selected))
    verify_checkpoints(selected)
    store.check_writable()
    store.write_plan(suite.name, plan_record(suite, all_cells))
    due: list[tuple[Cell, CellDir, str]] = []
    for cell in selected:
        cell_dir = store.cell_dir(suite.name, cell.relpath)
        status = cell_dir.status()
        if status == RUNNING:
            report.skipped[RUNNING_ELSEWHERE] += 1
        elif (status in FINISHED and not rerun_done) or (status == FAILED and not rerun_failed):
            report.skipped[status] += 1
        else:
            due.append((cell, cell_dir, status))
    for cell, cell_dir, _ in due:  # every cell.json read (or written) before any outcome is cleared
        prepare_cell(cell_dir, cell)
    for _, cell_dir, status in due:
        if status in FINISHED:
            cell_dir.clear_outcome()
    jobs = [Job(cell.label, cell_dir.path) for cell, cell_dir, _ in due]
    on_start()
    watch = IterationWatch(
        [WatchedCell(str(d.path), d.iterations_jsonl, c.config["budget"]["n_iterations"]) for c, d, _ in due],
        on_change=lambda snapshot: None,
        interval=WATCH_INTERVAL,
    )
    watch.poll()  # what partial cells ran before: the bar starts there and its rate counts only what follows
    bar = tqdm(
        total=watch.snapshot().total,
        initial=watch.started_with,
        desc=f"{suite.name} iterations",
        unit="it",
        smoothing=0,  # the ETA from the average rate since the start, not from the last few polls
        disable=not progress,
        dynamic_ncols=True,
    )

    def show(snapshot: Snapshot) -> None:
        bar.total, bar.n = snapshot.total, snapshot.done
        bar.set_postfix_str(
            f"cells {snapshot.cells_settled}/{snapshot.cells} done, {snapshot.cells_running} running", refresh=False
        )
        bar.refresh()

    def on_done(job: Job, outcome: Outcome) -> None:
        watch.settle(str(job.path), completed=outcome.ok)
        if outcome.ok:
            report.succeeded += 1
            report.diverged += CellDir(job.path).status() == DIVERGED
        elif outcome.busy:
            report.skipped[RUNNING_ELSEWHERE] += 1
            bar.write(f"{RUNNING_ELSEWHERE}: {job.label}")
        else:
            report.failed.append((job.label, outcome.error or "unknown error"))
            bar.write(f"failed: {job.label}: {outcome.error}")

    try:
        if progress:
            watch.on_change = show
            with watch:
                executor.run(jobs, on_done)
        else:
            executor.run(jobs, on_done)
    finally:
        bar.close()
    return report


__all__ = ["RunReport", "plan", "plan_record", "run_suite"]
