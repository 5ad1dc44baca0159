"""Read a suite's finished cells from the store into per-seed scores.

The per-seed score is declared up front: the **final score**, the mean of the last 10 % of a
cell's evaluations (at least one) of its task's ``score_metric`` (D4RL-normalised return for
locomotion, success rate for manipulation), and as a secondary sample-efficiency score the
**AUC**, the mean height of that metric's learning curve over env steps.

A **diverged** cell (its losses, parameters or an evaluation turned non-finite, run_cell.py) is
scored by the rule :data:`DIVERGED_RULE`: its curve keeps the evaluations it made and continues at
the task's floor at every evaluation its budget planned after the divergence (0 for the normalised
score and the success rate, the task's reference-minimum return for the return, or the cell's own
lowest return where the task has no reference scores), and each of its scores is at most the
lowest score of a finished cell of its task, so it never ranks above a cell that finished.

A row of a curve without its task's metric is an error naming the cell and the metric.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from adpo_bench.fileio import CorruptFile
from adpo_bench.stats import auc_score, final_score
from adpo_bench.store.layout import DIVERGED, DONE, CellDir, ResultStore
from adpo_bench.store.provenance import is_dirty

FINAL_FRACTION = 0.1
DIVERGED_RULE = (
    "a diverged cell's curve keeps the evaluations it made and continues at its task's floor (normalised score 0, "
    "i.e. the reference-minimum return; success rate 0) at every evaluation its budget planned after it diverged; "
    "each of its scores is the lower of that curve's and the lowest of the finished cells of its task, so a diverged "
    "cell never ranks above a finished one"
)
DEFAULT_VERDICTS: dict[str, Any] = {"control": "fdr", "alpha": 0.05}  # a plan recorded before [verdicts] existed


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
    dirty: bool = False  # its provenance names a checkout with uncommitted changes (or no commit)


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
    verdicts: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_VERDICTS))

    def select(self, **match: Any) -> list[CellResult]:
        return [c for c in self.cells if all(getattr(c, k) == v for k, v in match.items())]

    def scores(
        self, task: str, algorithm: str, arm: str, kind: str = "final", seeds: list[int] | None = None
    ) -> list[float]:
        """Per-seed scores in seed order; only ``seeds`` where given."""
        cells = sorted(self.select(task=task, algorithm=algorithm, arm=arm), key=lambda c: c.seed)
        return [getattr(c, kind) for c in cells if seeds is None or c.seed in seeds]


def metric_values(cell_dir: CellDir, curve: list[dict[str, Any]], metric: str) -> list[float]:
    """The task's metric at every evaluation; a row without it is an error naming the cell and the metric."""
    values = []
    for row in curve:
        value = row.get(metric)
        if not isinstance(value, int | float) or isinstance(value, bool):
            raise CorruptFile(
                f"{cell_dir.path}: curve.jsonl row of iteration {row.get('iteration')} has no {metric!r} "
                f"(its task's score metric), so the cell cannot be scored"
            )
        values.append(float(value))
    return values


def _below_finished(cells: list[CellResult]) -> list[CellResult]:
    """Diverged cells scored at most the lowest finished score of their task (final and AUC alike)."""
    lowest: dict[str, tuple[float, float]] = {}
    for c in cells:
        if c.diverged is None:
            final, auc = lowest.get(c.task, (c.final, c.auc))
            lowest[c.task] = (min(final, c.final), min(auc, c.auc))
    return [
        dataclasses.replace(c, final=min(c.final, lowest[c.task][0]), auc=min(c.auc, lowest[c.task][1]))
        if c.diverged is not None and c.task in lowest
        else c
        for c in cells
    ]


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


def _ran_dirty(cell_dir: CellDir) -> bool:
    """Whether the cell's recorded provenance names code nobody can check out (no cell.json: nothing to say)."""
    if not cell_dir.cell_json.exists():
        return False
    provenance = cell_dir.read_cell().get("provenance")
    return is_dirty(provenance if isinstance(provenance, dict) else {})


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
        verdicts={**DEFAULT_VERDICTS, **plan.get("verdicts", {})},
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
        values = metric_values(cell_dir, curve, metric)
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
                dirty=_ran_dirty(cell_dir),
            )
        )
    results.cells = _below_finished(results.cells)
    return results
