"""Read a suite's finished cells from the store into per-seed scores.

The per-seed score is declared up front: the **final score**, the mean of the last 10 % of a
cell's evaluations (at least one) of its task's ``score_metric`` (D4RL-normalised return for
locomotion, success rate for manipulation), and as a secondary sample-efficiency score the
**AUC**, the mean height of that metric's learning curve over env steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from adpo_bench.stats import auc_score, final_score
from adpo_bench.store.layout import DONE, ResultStore

FINAL_FRACTION = 0.1


@dataclass(frozen=True)
class CellResult:
    task: str
    algorithm: str
    arm: str
    seed: int
    cell_id: str
    metric: str
    steps: list[int]
    values: list[float]
    returns: list[float]
    final: float
    auc: float
    pretrained: float
    summary: dict[str, Any]


@dataclass
class SuiteResults:
    suite: str
    baseline: str
    arms: list[str]
    tasks: list[str]
    algorithms: list[str]
    metrics: dict[str, str]
    cells: list[CellResult] = field(default_factory=list)
    missing: int = 0
    sweep: dict[str, Any] | None = None

    def select(self, **match: Any) -> list[CellResult]:
        return [c for c in self.cells if all(getattr(c, k) == v for k, v in match.items())]

    def scores(self, task: str, algorithm: str, arm: str, kind: str = "final") -> list[float]:
        return [
            getattr(c, kind) for c in sorted(self.select(task=task, algorithm=algorithm, arm=arm), key=lambda c: c.seed)
        ]


def metric_value(row: dict[str, Any], metric: str) -> float:
    value = row.get(metric)
    return float(row["eval_return_mean"] if value is None else value)


def collect(store: ResultStore, suite: str) -> SuiteResults:
    plan = store.read_plan(suite)
    if plan is None:
        raise FileNotFoundError(f"no results for suite {suite!r} under {store.root} (run it first)")
    results = SuiteResults(
        suite=suite,
        baseline=plan["baseline"],
        arms=plan["arms"],
        tasks=plan["tasks"],
        algorithms=plan["algorithms"],
        metrics=plan["metrics"],
        sweep=plan.get("sweep"),
    )
    for record, cell_dir in store.planned_cells(suite):
        if cell_dir.status() != DONE:
            results.missing += 1
            continue
        curve = cell_dir.curve()
        metric = results.metrics[record["task"]]
        steps = [int(r["env_steps"]) for r in curve]
        values = [metric_value(r, metric) for r in curve]
        results.cells.append(
            CellResult(
                task=record["task"],
                algorithm=record["algorithm"],
                arm=record["arm"],
                seed=record["seed"],
                cell_id=record["cell_id"],
                metric=metric,
                steps=steps,
                values=values,
                returns=[float(r["eval_return_mean"]) for r in curve],
                final=final_score(values[1:] or values, FINAL_FRACTION),
                auc=auc_score(steps, values) if len(steps) > 1 else values[0],
                pretrained=values[0],
                summary=cell_dir.summary() or {},
            )
        )
    return results
