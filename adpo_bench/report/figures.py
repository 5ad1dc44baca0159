"""Plotly figure specifications (plain dicts) for the leaderboard site's interactive plots.

Each figure is ``{"id", "data", "layout"}``; the site's script hands it to ``Plotly.newPlot``. Numbers
are rounded to six significant digits, as the CSVs print them, so a figure's bytes follow from the
store alone. A trace's ``meta`` says what it shows (``kind``: band, mean, seed, cell, floor, ranking),
and a seed trace's ``meta.href`` is the page of its cell, which a click on the line opens.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from adpo_bench.report.collect import CellResult, SuiteResults
from adpo_bench.report.plots import METRIC_LABELS
from adpo_bench.report.tables import ordered_algorithms

COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22")
DASHES = ("dash", "dot", "dashdot")
LEGEND_ENTRY, LEGEND_MARGIN = 21, 160  # pixels
CellHref = Callable[[CellResult], str]  # a cell's page, relative to the page that links to it
CONFIG = {"displaylogo": False, "responsive": True, "showTips": False}


def rounded(value: float | None) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return float(f"{value:.6g}")


def _label(text: str) -> str:
    """Plotly reads its strings as a small subset of HTML, so store strings reach it escaped."""
    return html.escape(text, quote=False)


def arm_order(results: SuiteResults) -> list[str]:
    return [results.baseline, *[a for a in results.arms if a != results.baseline]]


def _style(index: int) -> tuple[str, str]:
    """(colour, dash) of the index-th arm: the baseline solid, the candidates dashed."""
    return COLOURS[index % len(COLOURS)], "solid" if index == 0 else DASHES[(index - 1) % len(DASHES)]


def _rgba(colour: str, alpha: float) -> str:
    red, green, blue = (int(colour[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({red},{green},{blue},{alpha})"


def metric_label(results: SuiteResults, task: str) -> str:
    metric = results.metrics[task]
    return METRIC_LABELS.get(metric, metric)


def seed_band(cells: list[CellResult]) -> tuple[list[int], list[float], list[float]]:
    """Env steps, mean and std (over seeds) of the cells' curves, cut to the shortest."""
    length = min(len(c.values) for c in cells)
    values = np.asarray([c.values[:length] for c in cells], dtype=float)
    return cells[0].steps[:length], values.mean(axis=0).tolist(), values.std(axis=0).tolist()


def _arm_traces(cells: list[CellResult], arm: str, index: int, cell_href: CellHref) -> list[dict[str, Any]]:
    colour, dash = _style(index)
    steps, mean, std = seed_band(cells)
    name = _label(arm)
    traces: list[dict[str, Any]] = [
        {
            "x": steps + steps[::-1],
            "y": [rounded(m + s) for m, s in zip(mean, std, strict=True)]
            + [rounded(m - s) for m, s in zip(mean[::-1], std[::-1], strict=True)],
            "mode": "lines",
            "fill": "toself",
            "fillcolor": _rgba(colour, 0.15),
            "line": {"width": 0},
            "hoverinfo": "skip",
            "legendgroup": arm,
            "showlegend": False,
            "name": f"{name} ± std",
            "meta": {"kind": "band", "arm": arm},
        },
        {
            "x": steps,
            "y": [rounded(m) for m in mean],
            "mode": "lines",
            "line": {"color": colour, "dash": dash, "width": 2.5},
            "legendgroup": arm,
            "name": f"{name} (mean of {len(cells)})",
            "hovertemplate": f"{name} mean: %{{y:.3f}} at %{{x}} steps<extra></extra>",
            "meta": {"kind": "mean", "arm": arm},
        },
    ]
    for cell in sorted(cells, key=lambda c: c.seed):
        traces.append(
            {
                "x": cell.steps,
                "y": [rounded(v) for v in cell.values],
                "customdata": [rounded(r) for r in cell.returns],
                "mode": "lines+markers",
                "line": {"color": colour, "dash": dash, "width": 1},
                "marker": {"size": 4},
                "opacity": 0.6,
                "visible": "legendonly",
                "legendgroup": f"{arm} seeds",
                "legendgrouptitle": {"text": f"{name} seeds"},
                "name": f"{name} seed {cell.seed}",
                "hovertemplate": f"{name} seed {cell.seed}: %{{y:.3f}} (return %{{customdata:.1f}}) at %{{x}} steps"
                "<extra>click: the cell's page</extra>",
                "meta": {"kind": "seed", "arm": arm, "seed": cell.seed, "href": cell_href(cell)},
            }
        )
    return traces


def _axes(x_title: str, y_title: str) -> dict[str, Any]:
    return {
        "xaxis": {"title": {"text": x_title}, "exponentformat": "SI", "zeroline": False},
        "yaxis": {"title": {"text": y_title}, "zeroline": False},
    }


def task_figures(results: SuiteResults, task: str, cell_href: CellHref) -> list[dict[str, Any]]:
    """One figure per algorithm: each arm's mean ± std band over seeds, its seeds' own lines on demand."""
    figures = []
    for algorithm in ordered_algorithms(results.algorithms):
        data: list[dict[str, Any]] = []
        for index, arm in enumerate(arm_order(results)):
            cells = results.select(task=task, algorithm=algorithm, arm=arm)
            if cells:
                data += _arm_traces(cells, arm, index, cell_href)
        if not data:
            continue
        entries = sum(t.get("showlegend", True) for t in data) + len({t["legendgroup"] for t in data})
        layout = {
            "title": {"text": _label(f"{task}: {algorithm} (mean ± 1 std over seeds)")},
            "legend": {"groupclick": "toggleitem"},
            "height": max(450, LEGEND_MARGIN + LEGEND_ENTRY * entries),  # tall enough for every legend entry
            "hovermode": "closest",
            "margin": {"t": 50},
            **_axes("env steps", metric_label(results, task)),
        }
        figures.append({"id": f"curve-{algorithm}", "data": data, "layout": layout})
    return figures


def cell_figure(results: SuiteResults, cell: CellResult) -> dict[str, Any]:
    """A cell's own curve; a diverged cell's floored evaluations (scored, never run) apart and dotted."""
    unevaluated = len((cell.diverged or {}).get("unevaluated") or [])
    made = len(cell.values) - unevaluated
    own = {
        "x": cell.steps[:made],
        "y": [rounded(v) for v in cell.values[:made]],
        "customdata": [rounded(r) for r in cell.returns[:made]],
        "mode": "lines+markers",
        "line": {"color": COLOURS[0]},
        "name": "evaluations",
        "hovertemplate": "%{y:.3f} (return %{customdata:.1f}) at %{x} steps<extra></extra>",
        "meta": {"kind": "cell"},
    }
    data = [own]
    if unevaluated:
        data.append(
            {
                "x": cell.steps[made - 1 :],
                "y": [rounded(v) for v in cell.values[made - 1 :]],
                "mode": "lines+markers",
                "line": {"color": COLOURS[3], "dash": "dot"},
                "name": "floor after divergence (scored, not run)",
                "meta": {"kind": "floor"},
            }
        )
    layout = {
        "title": {"text": _label(f"{cell.task}: {cell.algorithm}+{cell.arm}, seed {cell.seed}")},
        "hovermode": "closest",
        "margin": {"t": 50},
        **_axes("env steps", metric_label(results, cell.task)),
    }
    return {"id": "cell-curve", "data": data, "layout": layout}


def ranking_figure(task: str, label: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The task's methods by rank: mean final score with its 95 % bootstrap interval."""
    methods = [_label(r["method"]) for r in rows]
    means = [rounded(r["final_mean"]) for r in rows]
    trace = {
        "x": means,
        "y": methods,
        "mode": "markers",
        "type": "scatter",
        "marker": {"color": COLOURS[0], "size": 9},
        "error_x": {
            "type": "data",
            "symmetric": False,
            "array": [rounded(r["final_ci_high"] - r["final_mean"]) for r in rows],
            "arrayminus": [rounded(r["final_mean"] - r["final_ci_low"]) for r in rows],
        },
        "customdata": [[rounded(r["final_ci_low"]), rounded(r["final_ci_high"]), r["seeds"]] for r in rows],
        "hovertemplate": "%{y}: %{x:.3f} [%{customdata[0]:.3f}, %{customdata[1]:.3f}], %{customdata[2]} seeds"
        "<extra></extra>",
        "name": "final score",
        "meta": {"kind": "ranking"},
    }
    layout = {
        "title": {"text": _label(f"{task}: final {label}, mean and 95% CI over seeds")},
        "yaxis": {"autorange": "reversed", "automargin": True, "type": "category"},
        "xaxis": {"title": {"text": f"final {label}"}, "zeroline": False},
        "height": 120 + 28 * len(rows),
        "margin": {"t": 50},
        "showlegend": False,
    }
    return {"id": f"ranking-{task}", "data": [trace], "layout": layout}
