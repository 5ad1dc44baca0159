"""Verdict tables and rankings from collected results, as rows for Markdown and CSV."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats as scipy_stats

from adpo_bench.report.collect import SuiteResults
from adpo_bench.stats import Verdict, verdict_table

STUDY_NAMES = {"dppo": "ADPPO", "dipo": "ADIPO", "idql": "AIDQL", "dql": "ADQL", "qsm": "AQSM", "dawr": "ADAWR"}
STUDY_ORDER = ("dppo", "dipo", "idql", "dql", "qsm", "dawr")
CI_RESAMPLES = 10_000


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


def verdicts(results: SuiteResults, kind: str = "final", seed: int = 0) -> list[VerdictCell]:
    """Each candidate arm against the baseline, per (algorithm, task), Holm-corrected per arm's table."""
    out: list[VerdictCell] = []
    for arm in results.arms:
        if arm == results.baseline:
            continue
        pairs = {}
        for task in results.tasks:
            for algorithm in results.algorithms:
                candidate = results.scores(task, algorithm, arm, kind)
                baseline = results.scores(task, algorithm, results.baseline, kind)
                if candidate and baseline:
                    pairs[(task, algorithm)] = (candidate, baseline)
        table = verdict_table(pairs, seed=seed) if pairs else {}
        for task in results.tasks:
            for algorithm in ordered_algorithms(results.algorithms):
                out.append(VerdictCell(arm, task, algorithm, table.get((task, algorithm))))
    return out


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
                    }
                )
        task_rows.sort(key=lambda r: (-r["final_mean"], r["method"]))
        for rank, row in enumerate(task_rows, start=1):
            rows.append({"rank": rank, **row})
    return rows
