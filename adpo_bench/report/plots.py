"""Learning-curve figures: mean across seeds with a ±1 std band; baseline solid, candidates dashed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from adpo_bench.report.collect import CellResult, SuiteResults  # noqa: E402
from adpo_bench.report.tables import ordered_algorithms  # noqa: E402

METRIC_LABELS = {
    "normalized_score": "normalised return",
    "success_rate": "success rate",
    "eval_return_mean": "return",
}
LINESTYLES = ("--", ":", "-.")


def _mean_curve(cells: list[CellResult]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    length = min(len(c.values) for c in cells)
    steps = np.asarray(cells[0].steps[:length], dtype=float)
    values = np.asarray([c.values[:length] for c in cells])
    return steps, values.mean(axis=0), values.std(axis=0)


def plot_task(results: SuiteResults, task: str, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    colours = plt.get_cmap("tab10")
    candidates = [a for a in results.arms if a != results.baseline]
    for i, algorithm in enumerate(ordered_algorithms(results.algorithms)):
        for arm in [results.baseline, *candidates]:
            cells = results.select(task=task, algorithm=algorithm, arm=arm)
            if not cells:
                continue
            steps, mean, std = _mean_curve(cells)
            style = "-" if arm == results.baseline else LINESTYLES[candidates.index(arm) % len(LINESTYLES)]
            ax.plot(steps, mean, linestyle=style, color=colours(i % 10), label=f"{algorithm}+{arm} (n={len(cells)})")
            ax.fill_between(steps, mean - std, mean + std, color=colours(i % 10), alpha=0.15, linewidth=0)
    ax.set_xlabel("env steps")
    ax.set_ylabel(METRIC_LABELS.get(results.metrics[task], results.metrics[task]))
    ax.set_title(f"{results.suite}: {task} (mean ± 1 std over seeds)")
    _save(fig, ax, path)


def plot_sensitivity(results: SuiteResults, rows: list[dict], task: str, path: Path) -> None:
    """Final score against the swept value, per algorithm, with the baseline as a horizontal band."""
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    colours = plt.get_cmap("tab10")
    sweep: dict[str, Any] = results.sweep or {}
    values = [r["value"] for r in rows if r["task"] == task and r["value"] is not None]
    log_x = all(v > 0 for v in values) and max(values) / min(values) > 100
    for i, algorithm in enumerate(ordered_algorithms(results.algorithms)):
        mine = [r for r in rows if r["task"] == task and r["algorithm"] == algorithm]
        swept = sorted((r for r in mine if r["value"] is not None), key=lambda r: r["value"])
        if not swept:
            continue
        x = np.array([r["value"] for r in swept], dtype=float)
        y = np.array([r["final_mean"] for r in swept])
        err = np.array(
            [
                [r["final_mean"] - r["final_ci_low"] for r in swept],
                [r["final_ci_high"] - r["final_mean"] for r in swept],
            ]
        )
        colour = colours(i % 10)
        ax.errorbar(
            x,
            y,
            yerr=err,
            marker="o",
            linestyle="--",
            color=colour,
            capsize=3,
            label=f"{algorithm}+{sweep['arm']}",
        )
        for base in (r for r in mine if r["value"] is None):
            ax.axhline(
                base["final_mean"], color=colour, linestyle="-", linewidth=1, label=f"{algorithm}+{results.baseline}"
            )
            ax.axhspan(base["final_ci_low"], base["final_ci_high"], color=colour, alpha=0.1, linewidth=0)
    if log_x:
        ax.set_xscale("log")
    ax.set_xlabel(sweep["parameter"])
    ax.set_ylabel(f"final {METRIC_LABELS.get(results.metrics[task], results.metrics[task])}")
    ax.set_title(f"{results.suite}: {task} (mean, 95% CI over seeds)")
    _save(fig, ax, path)


def _save(fig: Any, ax: Any, path: Path) -> None:
    """Grid, legend and a PNG without the matplotlib version in its metadata (so bytes are stable)."""
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)
