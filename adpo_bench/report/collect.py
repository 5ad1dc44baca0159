"""Read a suite's finished cells from the store into per-seed scores.

The per-seed score is declared up front: the **final score**, the mean of the last 10 % of a
cell's evaluations (at least one) of its task's ``score_metric`` (D4RL-normalised return for
locomotion, success rate for manipulation), and as a secondary sample-efficiency score the
**AUC**, the mean height of that metric's learning curve over env steps.

A **diverged** cell (its losses, parameters or an evaluation turned non-finite, run_cell.py) is
scored by the rule :data:`DIVERGED_RULE`: its curve keeps the evaluations it made and continues at
the task's floor at every evaluation its budget planned after the divergence, so both scores
count the collapse. The floor is 0 for the normalised score and the success rate, the task's
reference-minimum return (normalised 0) for the return, or the cell's own lowest return where the
task has no reference scores.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from adpo_bench.fileio import CorruptFile
from adpo_bench.stats import auc_score, final_score
from adpo_bench.store.layout import DIVERGED, DONE, CellDir, ResultStore

FINAL_FRACTION = 0.1
DIVERGED_RULE = (
    "a diverged cell keeps the evaluations it made and scores its task's floor (normalised score 0, i.e. the "
    "reference-minimum return; success rate 0) at every evaluation its budget planned after it diverged"
)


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
    diverged: dict[str, Any] | None = None  # where it stopped (iteration, quantity), for a diverged cell


@dataclass
class SuiteResults:
    suite: str
    baseline: str
    arms: list[str]
    tasks: list[str]
    algorithms: list[str]
    metrics: dict[str, str]
    cells: list[CellResult] = field(default_factory=list)
    missing: int = 0  # planned cells with no finished (or diverged) result yet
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


def _floored(cell_dir: CellDir, divergence: dict[str, Any], curve: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The curve a diverged cell is scored on: its own evaluations, then the floor where it made none."""
    try:
        task = cell_dir.read_cell()["cell"]["config"]["task"]
        unevaluated = [(int(i), int(steps)) for i, steps in divergence["unevaluated"]]
    except (KeyError, TypeError, ValueError) as exc:
        raise CorruptFile(
            f"{cell_dir.path}: cell.json or diverged.json lacks what scoring a diverged cell needs ({exc}); "
            "delete the cell's summary.json and diverged.json, then `adpo-bench run` runs it again"
        ) from None
    normalised = task.get("score_min") is not None and task.get("score_max") is not None
    floor_return = task["score_min"] if normalised else min(float(r["eval_return_mean"]) for r in curve)
    floor = {
        "eval_return_mean": float(floor_return),
        "normalized_score": 0.0 if normalised else None,
        "success_rate": 0.0 if task.get("has_success") else None,
    }
    return [*curve, *({"iteration": i, "env_steps": steps, **floor} for i, steps in unevaluated)]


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
        status = cell_dir.status()
        curve = cell_dir.curve() if status in (DONE, DIVERGED) else []
        if not curve:
            results.missing += 1
            continue
        divergence = cell_dir.divergence() if status == DIVERGED else None
        if divergence is not None:
            curve = _floored(cell_dir, divergence, curve)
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
                diverged=divergence,
            )
        )
    return results
