"""Verdict tables and rankings from collected results, as rows for Markdown and CSV.

Each table has a fixed column set (the ``*_COLUMNS`` constants), whatever its rows hold.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats as scipy_stats

from adpo_bench.report.collect import SuiteResults
from adpo_bench.report.study import STUDY_LABEL, TABLE1
from adpo_bench.stats import Control, Verdict, aggregate_iqm, average_poi, verdict_table

STUDY_NAMES = {"dppo": "ADPPO", "dipo": "ADIPO", "idql": "AIDQL", "dql": "ADQL", "qsm": "AQSM", "dawr": "ADAWR"}
STUDY_ORDER = ("dppo", "dipo", "idql", "dql", "qsm", "dawr")
CI_RESAMPLES = 10_000

VERDICT_COLUMNS = ("arm", "task", "algorithm", *(f.name for f in dataclasses.fields(Verdict)))
RANKING_COLUMNS = (
    "rank",
    "task",
    "method",
    "algorithm",
    "arm",
    "metric",
    "final_mean",
    "final_ci_low",
    "final_ci_high",
    "auc_mean",
    "pretrained_mean",
    "final_return_mean",
    "pretrained_return_mean",
    "seeds",
    "diverged",
)
STUDY_COLUMNS = ("task", "algorithm", "study", "study_label", "ours", "agree")
AGGREGATE_COLUMNS = (
    "method",
    "algorithm",
    "arm",
    "tasks",
    "runs",
    "iqm",
    "iqm_ci_low",
    "iqm_ci_high",
    "avg_poi",
    "avg_poi_ci_low",
    "avg_poi_ci_high",
)
SENSITIVITY_COLUMNS = (
    "task",
    "algorithm",
    "arm",
    "parameter",
    "value",
    "final_mean",
    "final_ci_low",
    "final_ci_high",
    "seeds",
)


def ordered_algorithms(algorithms: list[str]) -> list[str]:
    known = [a for a in STUDY_ORDER if a in algorithms]
    return known + sorted(a for a in algorithms if a not in STUDY_ORDER)


def column_name(algorithm: str, arm: str) -> str:
    if arm == "adapg" and algorithm in STUDY_NAMES:
        return STUDY_NAMES[algorithm]
    return f"{algorithm}+{arm}"


@dataclass(frozen=True)
class VerdictCell:
    arm: str
    task: str
    algorithm: str
    verdict: Verdict | None  # None: a side has no finished seed


def candidate_arms(results: SuiteResults) -> list[str]:
    return [a for a in results.arms if a != results.baseline]


def _pairs(
    results: SuiteResults, arms: list[str], kind: str, seeds: list[int] | None = None
) -> dict[tuple[str, str, str], tuple[list[float], list[float]]]:
    pairs = {}
    for arm in arms:
        for task in results.tasks:
            for algorithm in results.algorithms:
                candidate = results.scores(task, algorithm, arm, kind, seeds)
                baseline = results.scores(task, algorithm, results.baseline, kind, seeds)
                if candidate and baseline:
                    pairs[(arm, task, algorithm)] = (candidate, baseline)
    return pairs


def verdict_family(results: SuiteResults) -> tuple[str, Control]:
    """What one family of hypotheses is, and the error controlled over it, for this suite's tables.

    A suite's family is each candidate arm's table. A sweep's arms share the baseline's seeds, so
    its comparisons are dependent: one family over every swept value, Bonferroni (valid under any
    dependence).
    """
    if results.sweep is not None:
        return "every (value, task, algorithm) cell of the sweep", "fwer"
    return "each candidate arm's table (every task x algorithm cell of it)", results.verdicts["control"]


def verdicts(results: SuiteResults, kind: str = "final") -> list[VerdictCell]:
    """Each candidate arm against the baseline, per (algorithm, task), one family per table (or per sweep)."""
    _, control = verdict_family(results)
    arms = candidate_arms(results)
    families = [arms] if results.sweep is not None else [[arm] for arm in arms]
    decided: dict[tuple[str, str, str], Verdict] = {}
    for family in families:
        pairs = _pairs(results, family, kind)
        decided.update(verdict_table(pairs, alpha=results.verdicts["alpha"], control=control))
    return [
        VerdictCell(arm, task, algorithm, decided.get((arm, task, algorithm)))
        for arm in arms
        for task in results.tasks
        for algorithm in ordered_algorithms(results.algorithms)
    ]


@dataclass(frozen=True)
class SelectedValue:
    """A sweep's value chosen on the selection seeds, and its verdict on the fresh ones."""

    task: str
    algorithm: str
    value: Any
    arm: str
    selection_mean: float
    verdict: Verdict | None


def selection_split(results: SuiteResults) -> tuple[list[int], list[int]] | None:
    """(selection seeds, fresh seeds) of a sweep that names its selection seeds, else None."""
    if results.sweep is None or "select_seeds" not in results.sweep:
        return None
    chosen = list(results.sweep["select_seeds"])
    seen = sorted({c.seed for c in results.cells})
    return chosen, [s for s in seen if s not in chosen]


def selected_values(results: SuiteResults) -> list[SelectedValue]:
    """Per (task, algorithm): the value with the best mean final score on the selection seeds, tested
    against the baseline on the fresh seeds only (one family over the (task, algorithm) cells)."""
    split = selection_split(results)
    if split is None or results.sweep is None:
        return []
    chosen_seeds, fresh = split
    picks: dict[tuple[str, str], tuple[str, Any, float]] = {}
    for arm, value in results.sweep["arms"].items():
        for task in results.tasks:
            for algorithm in results.algorithms:
                finals = results.scores(task, algorithm, arm, seeds=chosen_seeds)
                if finals and ((task, algorithm) not in picks or float(np.mean(finals)) > picks[(task, algorithm)][2]):
                    picks[(task, algorithm)] = (arm, value, float(np.mean(finals)))
    pairs = {}
    for (task, algorithm), (arm, _, _) in picks.items():
        candidate = results.scores(task, algorithm, arm, seeds=fresh)
        baseline = results.scores(task, algorithm, results.baseline, seeds=fresh)
        if candidate and baseline:
            pairs[(task, algorithm)] = (candidate, baseline)
    decided = verdict_table(pairs, alpha=results.verdicts["alpha"], control=results.verdicts["control"])
    return [
        SelectedValue(task, algorithm, value, arm, mean, decided.get((task, algorithm)))
        for (task, algorithm), (arm, value, mean) in sorted(picks.items())
    ]


def mean_ci(values: list[float], seed: int = 0) -> tuple[float, float, float]:
    """Mean with a 95 % percentile-bootstrap interval over seeds (the point where n < 2)."""
    mean = float(np.mean(values))
    if len(values) < 2 or np.ptp(values) == 0:
        return mean, mean, mean
    res = scipy_stats.bootstrap(
        (np.asarray(values),), np.mean, n_resamples=CI_RESAMPLES, method="percentile", rng=np.random.default_rng(seed)
    )
    return mean, float(res.confidence_interval.low), float(res.confidence_interval.high)


def rankings(results: SuiteResults) -> list[dict[str, Any]]:
    rows = []
    for task in results.tasks:
        task_rows: list[dict[str, Any]] = []
        for algorithm in ordered_algorithms(results.algorithms):
            for arm in results.arms:
                cells = results.select(task=task, algorithm=algorithm, arm=arm)
                if not cells:
                    continue
                finals = [c.final for c in sorted(cells, key=lambda c: c.seed)]
                mean, low, high = mean_ci(finals)
                task_rows.append(
                    {
                        "task": task,
                        "method": f"{algorithm}+{arm}",
                        "algorithm": algorithm,
                        "arm": arm,
                        "metric": results.metrics[task],
                        "final_mean": mean,
                        "final_ci_low": low,
                        "final_ci_high": high,
                        "auc_mean": float(np.mean([c.auc for c in cells])),
                        "pretrained_mean": float(np.mean([c.pretrained for c in cells])),
                        "final_return_mean": float(np.mean([c.returns[-1] for c in cells])),
                        "pretrained_return_mean": float(np.mean([c.returns[0] for c in cells])),
                        "seeds": len(cells),
                        "diverged": sum(c.diverged is not None for c in cells),
                    }
                )
        task_rows.sort(key=lambda r: (-r["final_mean"], r["method"]))
        for rank, row in enumerate(task_rows, start=1):
            rows.append({"rank": rank, **row})
    return rows


def study_rows(cells: list[VerdictCell]) -> list[dict[str, Any]]:
    """Our verdict of the `adapg` arm beside the study's Table 1, cell by cell."""
    rows = []
    for c in cells:
        mark = TABLE1.get((c.task, c.algorithm))
        if c.arm != "adapg" or mark is None:
            continue
        ours = c.verdict.label if c.verdict is not None else "no data"
        rows.append(
            {
                "task": c.task,
                "algorithm": c.algorithm,
                "study": mark,
                "study_label": STUDY_LABEL[mark],
                "ours": ours,
                "agree": None if c.verdict is None else STUDY_LABEL[mark] == ours,
            }
        )
    return rows


def aggregate_rows(results: SuiteResults) -> list[dict[str, Any]]:
    """IQM of final scores per method over every task (stratified CI), and each candidate's average PoI."""
    rows = []
    for algorithm in ordered_algorithms(results.algorithms):
        baseline = {t: results.scores(t, algorithm, results.baseline) for t in results.tasks}
        baseline = {t: v for t, v in baseline.items() if v}
        for arm in results.arms:
            scores = {t: results.scores(t, algorithm, arm) for t in results.tasks}
            scores = {t: v for t, v in scores.items() if v}
            if not scores:
                continue
            iqm, iqm_low, iqm_high = aggregate_iqm(scores, seed=0)
            row: dict[str, Any] = {
                "method": f"{algorithm}+{arm}",
                "algorithm": algorithm,
                "arm": arm,
                "tasks": len(scores),
                "runs": sum(len(v) for v in scores.values()),
                "iqm": iqm,
                "iqm_ci_low": iqm_low,
                "iqm_ci_high": iqm_high,
                "avg_poi": None,
                "avg_poi_ci_low": None,
                "avg_poi_ci_high": None,
            }
            pairs = {t: (scores[t], baseline[t]) for t in scores if t in baseline}
            if arm != results.baseline and pairs:
                row["avg_poi"], row["avg_poi_ci_low"], row["avg_poi_ci_high"] = average_poi(pairs, seed=0)
            rows.append(row)
    return rows


def sensitivity_rows(results: SuiteResults) -> list[dict[str, Any]]:
    """For a sweep: the final score per (task, algorithm, swept value), and the baseline's."""
    if results.sweep is None:
        return []
    rows = []
    for task in results.tasks:
        for algorithm in ordered_algorithms(results.algorithms):
            for arm, value in [(results.baseline, None), *results.sweep["arms"].items()]:
                finals = results.scores(task, algorithm, arm)
                if not finals:
                    continue
                mean, low, high = mean_ci(finals)
                rows.append(
                    {
                        "task": task,
                        "algorithm": algorithm,
                        "arm": arm,
                        "parameter": results.sweep["parameter"],
                        "value": value,
                        "final_mean": mean,
                        "final_ci_low": low,
                        "final_ci_high": high,
                        "seeds": len(finals),
                    }
                )
    return rows


def best_values(rows: list[dict[str, Any]]) -> dict[tuple[str, str], Any]:
    """(task, algorithm) → the swept value with the highest mean final score."""
    best: dict[tuple[str, str], dict[str, Any]] = {}
    for row in rows:
        if row["value"] is None:
            continue
        key = (row["task"], row["algorithm"])
        if key not in best or row["final_mean"] > best[key]["final_mean"]:
            best[key] = row
    return {k: v["value"] for k, v in best.items()}
