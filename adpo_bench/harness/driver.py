"""Drive a suite: plan it, record the plan, prepare every selected cell, run the ones due."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from tqdm.auto import tqdm

from adpo_bench.checkpoints.io import load_checkpoint
from adpo_bench.executors.base import Executor, Job, Outcome
from adpo_bench.harness.plan import Cell, plan
from adpo_bench.harness.run_cell import prepare_cell
from adpo_bench.harness.suite import Suite
from adpo_bench.store.layout import DONE, FAILED, RUNNING, ResultStore


@dataclass
class RunReport:
    planned: int = 0
    selected: int = 0
    skipped: Counter[str] = field(default_factory=Counter)
    succeeded: int = 0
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
    """Refuse to start when a checkpoint the cells need is missing or not the planned file."""
    from adpo_bench import registry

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
) -> RunReport:
    report = RunReport(planned=len(all_cells), selected=len(selected))
    verify_checkpoints(selected)
    store.check_writable()
    store.write_plan(suite.name, plan_record(suite, all_cells))
    jobs = []
    for cell in selected:
        cell_dir = store.cell_dir(suite.name, cell.relpath)
        status = cell_dir.status()
        if status == RUNNING or (status == DONE and not rerun_done) or (status == FAILED and not rerun_failed):
            report.skipped[status] += 1
            continue
        if status == DONE:
            cell_dir.summary_json.unlink()
            cell_dir.reset_logs()
        prepare_cell(cell_dir, cell)
        jobs.append(Job(cell.label, cell_dir.path))

    bar = tqdm(total=len(jobs), desc=f"{suite.name} cells", unit="cell", disable=not progress)

    def on_done(job: Job, outcome: Outcome) -> None:
        if outcome.ok:
            report.succeeded += 1
        else:
            report.failed.append((job.label, outcome.error or "unknown error"))
            bar.write(f"failed: {job.label}: {outcome.error}")
        bar.update(1)

    try:
        executor.run(jobs, on_done)
    finally:
        bar.close()
    return report


__all__ = ["RunReport", "plan", "plan_record", "run_suite"]
