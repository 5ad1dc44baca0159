"""A suite's verdicts as a plain-text table for the terminal (the end of ``adpo-bench run``)."""

from __future__ import annotations

from adpo_bench.report.collect import SuiteResults, collect
from adpo_bench.report.plots import METRIC_LABELS
from adpo_bench.report.study import BEYOND_MARK, BEYOND_NOTE, beyond_study, task_label
from adpo_bench.report.tables import ordered_algorithms, verdicts
from adpo_bench.store.layout import ResultStore


def _mean(values: list[float]) -> str:
    return f"{sum(values) / len(values):.3f}" if values else "–"


def verdict_table(results: SuiteResults) -> str:
    """Per candidate arm: one row per (task, algorithm) with both arms' mean final score and the verdict."""
    cells = {(c.arm, c.task, c.algorithm): c for c in verdicts(results)}
    metrics = ", ".join(sorted({METRIC_LABELS.get(m, m) for m in results.metrics.values()}))
    lines = []
    for arm in [a for a in results.arms if a != results.baseline]:
        header = [
            "task",
            "algorithm",
            results.baseline,
            arm,
            "verdict",
            "PoI, shift [interval] (level), adjusted p (seeds)",
        ]
        rows = []
        for task in results.tasks:
            for algorithm in ordered_algorithms(results.algorithms):
                cell = cells.get((arm, task, algorithm))
                baseline = results.scores(task, algorithm, results.baseline)
                candidate = results.scores(task, algorithm, arm)
                if cell is None or not (baseline or candidate):  # neither side ran (a partial selection)
                    continue
                v = cell.verdict
                rows.append(
                    [
                        task_label(task),
                        algorithm,
                        _mean(baseline),
                        _mean(candidate),
                        "no data" if v is None else v.label,
                        "" if v is None else f"{v.statistic_text()} ({v.n_candidate}v{v.n_baseline})",
                    ]
                )
        widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
        lines.append(f"{results.suite}: {arm} against {results.baseline} (final {metrics}, mean over seeds)")
        for row in [header, *rows]:
            lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip())
    if beyond_study(results.tasks):
        lines.append(f"  {BEYOND_MARK} {BEYOND_NOTE}")
    if results.missing:
        lines.append(f"  ({results.missing} planned cell(s) have no finished result yet and are left out)")
    return "\n".join(lines)


def suite_verdicts(store: ResultStore, suite: str) -> str:
    return verdict_table(collect(store, suite))
