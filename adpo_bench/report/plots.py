"""Learning-curve figures: mean across seeds with a ±1 std band; baseline solid, candidates dashed."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import EngFormatter  # noqa: E402

from adpo_bench.report.collect import CellResult, SuiteResults  # noqa: E402
from adpo_bench.report.tables import ordered_algorithms  # noqa: E402

METRIC_LABELS = {
    "normalized_score": "normalised return",
    "success_rate": "success rate",
    "eval_return_mean": "return",
}
LINESTYLES = ("--", ":", "-.")
PANEL_COLUMNS = 3
PANEL_INCHES = (4.2, 3.0)  # width, height of one algorithm's panel
TITLE_INCHES = 0.35


def _mean_curve(cells: list[CellResult]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    length = min(len(c.values) for c in cells)
    steps = np.asarray(cells[0].steps[:length], dtype=float)
    values = np.asarray([c.values[:length] for c in cells])
    return steps, values.mean(axis=0), values.std(axis=0)


def return_scale(results: SuiteResults, task: str) -> tuple[float, float] | None:
    """(slope, intercept) with return = slope * value + intercept, when the task's metric is its
    normalised return (so a raw-return axis can stand beside it); fitted from the stored rows."""
    if results.metrics[task] != "normalized_score":
        return None
    cells = results.select(task=task)
    values = np.concatenate([c.values for c in cells])
    returns = np.concatenate([c.returns for c in cells])
    if np.ptp(values) == 0 or np.allclose(values, returns):
        return None
    slope, intercept = np.polyfit(values, returns, 1)
    if np.max(np.abs(slope * values + intercept - returns)) > 1e-6 * max(1.0, float(np.ptp(returns))):
        return None
    return float(slope), float(intercept)


def _linear(slope: float, intercept: float) -> tuple[Callable[[Any], Any], Callable[[Any], Any]]:
    """The map value → slope·value + intercept and its inverse (a secondary axis needs both)."""

    def forward(value: Any) -> Any:
        return slope * value + intercept

    def inverse(value: Any) -> Any:
        return (value - intercept) / slope

    return forward, inverse


def plot_task(results: SuiteResults, task: str, path: Path) -> None:
    """One panel per algorithm (each with its own env-step axis), the arms overlaid, one y scale for all;
    a normalised return gets the raw return on the right-hand axis."""
    algorithms = [a for a in ordered_algorithms(results.algorithms) if results.select(task=task, algorithm=a)]
    columns = min(PANEL_COLUMNS, len(algorithms))
    rows = math.ceil(len(algorithms) / columns)
    arms = [results.baseline, *[a for a in results.arms if a != results.baseline]]
    legend_columns = min(len(arms), 3 * columns)
    legend_inches = TITLE_INCHES + 0.25 * math.ceil(len(arms) / legend_columns)  # the title, the legend's rows
    fig, axes = plt.subplots(
        rows,
        columns,
        figsize=(max(6.4, PANEL_INCHES[0] * columns), PANEL_INCHES[1] * rows + 0.5 + legend_inches),
        dpi=100,
        sharey=True,
        squeeze=False,
    )
    colours = plt.get_cmap("tab10")
    scale = return_scale(results, task)
    raw_axis = None if scale is None else _linear(*scale)
    label = METRIC_LABELS.get(results.metrics[task], results.metrics[task])
    for index, ax in enumerate(axes.flat):
        if index >= len(algorithms):
            ax.set_visible(False)
            continue
        algorithm = algorithms[index]
        seeds = []
        for k, arm in enumerate(arms):
            cells = results.select(task=task, algorithm=algorithm, arm=arm)
            if not cells:
                continue
            seeds.append(len(cells))
            steps, mean, std = _mean_curve(cells)
            style = "-" if k == 0 else LINESTYLES[(k - 1) % len(LINESTYLES)]
            ax.plot(steps, mean, linestyle=style, color=colours(k % 10), label=arm)
            ax.fill_between(steps, mean - std, mean + std, color=colours(k % 10), alpha=0.15, linewidth=0)
        n = str(seeds[0]) if len(set(seeds)) == 1 else "/".join(map(str, seeds))
        ax.set_title(f"{algorithm} (n={n} per arm)" if len(set(seeds)) == 1 else f"{algorithm} (n={n})", fontsize=10)
        ax.grid(alpha=0.3)
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))  # 40k, 1.2M
        if index % columns == 0:
            ax.set_ylabel(label)
        if index >= len(algorithms) - columns:
            ax.set_xlabel("env steps")
        last_in_row = index % columns == columns - 1 or index == len(algorithms) - 1
        if raw_axis is not None and last_in_row:
            ax.secondary_yaxis("right", functions=raw_axis).set_ylabel("return")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    height = fig.get_figheight()
    fig.legend(
        handles, labels, loc="upper center", bbox_to_anchor=(0.5, 1 - TITLE_INCHES / height), ncol=legend_columns
    )
    fig.suptitle(f"{results.suite}: {task} (mean ± 1 std over seeds)", x=0.01, y=0.99, ha="left", va="top")
    fig.tight_layout(rect=(0, 0, 1, 1 - legend_inches / height))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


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
