"""Leaderboards: a pure function of the result store, byte-identical when regenerated.

``<out>/<suite>/README.md`` (verdicts, rankings, curves), ``verdicts.csv``, ``rankings.csv``,
``scores.csv`` (every cell's numbers), ``aggregates.csv``, ``curves/<task>.png`` and, apart from
them, ``timings.csv``: each cell's wall time and env steps per second, which depend on the machine
and so differ between two runs that agree on every other byte; ``site/``, the same results as
static HTML pages (:mod:`adpo_bench.report.site`), whose scripts lie once for every suite in
``<out>/_site_assets/``. ``.leaderboard-files.json`` (in a suite's folder and in the assets folder)
lists what the leaderboard wrote; a regeneration deletes only files listed there that it no longer
writes, never anything else in the folder.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from adpo_bench.fileio import atomic_write_bytes, atomic_write_json
from adpo_bench.names import PathEscape, inside
from adpo_bench.report.collect import DIVERGED_RULE, FINAL_FRACTION, SuiteResults, collect
from adpo_bench.report.plots import METRIC_LABELS, plot_sensitivity, plot_task
from adpo_bench.report.site import ASSETS_DIR, asset_files, site_pages, write_site
from adpo_bench.report.study import BEYOND_MARK, BEYOND_NOTE, TABLE2_OMEGA, beyond_study, task_label
from adpo_bench.report.tables import (
    AGGREGATE_COLUMNS,
    RANKING_COLUMNS,
    SENSITIVITY_COLUMNS,
    STUDY_COLUMNS,
    VERDICT_COLUMNS,
    SelectedValue,
    VerdictCell,
    aggregate_rows,
    best_values,
    column_name,
    ordered_algorithms,
    rankings,
    selected_values,
    selection_split,
    sensitivity_rows,
    study_rows,
    verdict_family,
    verdicts,
)
from adpo_bench.stats import CONTROL_TEXT, Verdict
from adpo_bench.store.layout import ResultStore

MANIFEST = ".leaderboard-files.json"
SCORE_COLUMNS = (
    "task",
    "algorithm",
    "arm",
    "seed",
    "cell_id",
    "metric",
    "outcome",
    "diverged_at",
    "final",
    "auc",
    "pretrained",
    "pretrained_return",
    "final_return",
    "env_steps",
)
SELECTED_COLUMNS = (
    "task",
    "algorithm",
    "arm",
    "value",
    "selection_mean",
    *(f.name for f in dataclasses.fields(Verdict)),
)
TIMING_COLUMNS = ("task", "algorithm", "arm", "seed", "cell_id", "iterations", "wall_time_s", "mean_env_steps_per_s")


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return "" if value is None else str(value)


def _csv(rows: list[dict[str, Any]], columns: Sequence[str]) -> bytes:
    """``columns`` as the header, whatever the rows hold; a cell a row lacks is empty."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(columns), restval="", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _fmt(v) for k, v in row.items()})
    return buffer.getvalue().encode()


def _markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def rule_text(results: SuiteResults) -> str:
    """How the verdicts were decided: test, family, error controlled, level, interval."""
    family, control = verdict_family(results)
    alpha = results.verdicts["alpha"]
    level = (
        "1 − Rα/m for R verdicts among m cells, Benjamini and Yekutieli's false-coverage-rate level"
        if control == "fdr"
        else "1 − α/m for m cells, simultaneous"
    )
    return (
        "Verdicts: per cell an exact two-sided Mann–Whitney test of the candidate's scores against the baseline's "
        f"(ties count against a verdict); one family of hypotheses: {family}; error controlled: the "
        f"{CONTROL_TEXT[control]} at α = {alpha:g}; the direction is the side the candidate wins. The interval is the "
        "candidate's shift over the baseline in the score's units (Hodges–Lehmann estimate, the exact interval that "
        f"inverts the same test) at the level the procedure decides at ({level}), so a cell is *above* or *below* "
        "exactly when its interval excludes 0. PoI: the probability of improvement; p: the adjusted p-value. "
        "*insufficient*: no outcome at these seed counts could be decided."
    )


def _verdict_text(cell: VerdictCell) -> str:
    if cell.verdict is None:
        return "no data"
    v = cell.verdict
    return f"**{v.label}** ({v.statistic_text()}, n={v.n_candidate}v{v.n_baseline})"


def selected_rows(selected: list[SelectedValue]) -> list[dict[str, Any]]:
    return [
        {
            "task": s.task,
            "algorithm": s.algorithm,
            "arm": s.arm,
            "value": s.value,
            "selection_mean": s.selection_mean,
            **({"label": "no data"} if s.verdict is None else s.verdict.as_dict()),
        }
        for s in selected
    ]


def verdict_rows(cells: list[VerdictCell]) -> list[dict[str, Any]]:
    rows = []
    for c in cells:
        v = c.verdict
        rows.append(
            {
                "arm": c.arm,
                "task": c.task,
                "algorithm": c.algorithm,
                **({"label": "no data"} if v is None else {k: val for k, val in v.as_dict().items()}),
            }
        )
    return rows


def score_rows(results: SuiteResults) -> list[dict[str, Any]]:
    return [
        {
            "task": c.task,
            "algorithm": c.algorithm,
            "arm": c.arm,
            "seed": c.seed,
            "cell_id": c.cell_id,
            "metric": c.metric,
            "outcome": "finished" if c.diverged is None else "diverged",
            "diverged_at": None if c.diverged is None else c.diverged.get("iteration"),
            "final": c.final,
            "auc": c.auc,
            "pretrained": c.pretrained,
            "pretrained_return": c.returns[0],
            "final_return": c.returns[-1],
            "env_steps": c.steps[-1],
        }
        for c in sorted(results.cells, key=lambda c: (c.task, c.algorithm, c.arm, c.seed))
    ]


def timing_rows(results: SuiteResults) -> list[dict[str, Any]]:
    """Machine-dependent numbers, kept out of every other table."""
    return [
        {
            "task": c.task,
            "algorithm": c.algorithm,
            "arm": c.arm,
            "seed": c.seed,
            "cell_id": c.cell_id,
            "iterations": c.summary.get("iterations"),
            "wall_time_s": c.summary.get("wall_time_s"),
            "mean_env_steps_per_s": c.summary.get("mean_env_steps_per_s"),
        }
        for c in sorted(results.cells, key=lambda c: (c.task, c.algorithm, c.arm, c.seed))
    ]


def _diverged_section(results: SuiteResults) -> list[str]:
    diverged = sorted(
        (c for c in results.cells if c.diverged is not None), key=lambda c: (c.task, c.algorithm, c.arm, c.seed)
    )
    if not diverged:
        return []
    return [
        "## Diverged cells",
        "",
        f"{len(diverged)} cell(s) stopped when a loss, a parameter or an evaluation turned non-finite. Scoring: "
        f"{DIVERGED_RULE}.",
        "",
        _markdown_table(
            ["task", "method", "seed", "diverged at iteration", "quantity", "last evaluation"],
            [
                [
                    c.task,
                    f"{c.algorithm}+{c.arm}",
                    str(c.seed),
                    str(c.diverged.get("iteration")),
                    f"{c.diverged.get('quantity')} = {c.diverged.get('value')}",
                    f"iteration {c.diverged.get('last_evaluation')}",
                ]
                for c in diverged
                if c.diverged is not None
            ],
        ),
        "",
    ]


def _interval(mean: float | None, low: float | None, high: float | None) -> str:
    return "–" if mean is None else f"{mean:.3f} [{low:.3f}, {high:.3f}]"


def _study_section(results: SuiteResults, rows: list[dict[str, Any]]) -> list[str]:
    if not rows:
        return []
    algorithms = ordered_algorithms(results.algorithms)
    lookup = {(r["task"], r["algorithm"]): r for r in rows}
    table = []
    for task in results.tasks:
        cells = []
        for a in algorithms:
            r = lookup.get((task, a))
            cells.append("–" if r is None else f"{r['ours']} / {r['study']}")
        table.append([task, *cells])
    agreeing = [r["agree"] for r in rows if r["agree"] is not None]
    summary = f"{sum(agreeing)} of {len(agreeing)} comparable cells agree."
    return [
        "### Beside the study's Table 1",
        "",
        "Each cell: our verdict / the study's mark (Y = above, -- = on par, read from its curves; "
        "– where the study has no such task). " + summary,
        "",
        _markdown_table(["task", *[column_name(a, "adapg") for a in algorithms]], table),
        "",
    ]


def _aggregate_section(rows: list[dict[str, Any]]) -> list[str]:
    if not rows:
        return []
    return [
        "## Aggregate over tasks",
        "",
        "IQM of the per-seed final scores pooled over tasks, and the candidate's probability of improvement "
        "over the baseline averaged over tasks; 95 % intervals from a bootstrap stratified by task.",
        "",
        _markdown_table(
            ["method", "tasks", "runs", "IQM [95% CI]", "average PoI vs baseline [95% CI]"],
            [
                [
                    r["method"],
                    str(r["tasks"]),
                    str(r["runs"]),
                    _interval(r["iqm"], r["iqm_ci_low"], r["iqm_ci_high"]),
                    _interval(r["avg_poi"], r["avg_poi_ci_low"], r["avg_poi_ci_high"]),
                ]
                for r in rows
            ],
        ),
        "",
    ]


def _sensitivity_section(results: SuiteResults, rows: list[dict[str, Any]], selected: list[SelectedValue]) -> list[str]:
    if not rows or results.sweep is None:
        return []
    parameter = results.sweep["parameter"]
    algorithms = [a for a in ordered_algorithms(results.algorithms) if any(r["algorithm"] == a for r in rows)]
    parts = [f"## Sensitivity to `{parameter}` of `{results.sweep['arm']}`", ""]
    best = {(s.task, s.algorithm): s.value for s in selected} if selected else best_values(rows)
    header = ["task", *[column_name(a, results.sweep["arm"]) for a in algorithms]]
    with_study = parameter == "omega" and results.sweep["arm"] == "adapg"
    table = []
    for task in results.tasks:
        cells = []
        for a in algorithms:
            value = best.get((task, a))
            text = "–" if value is None else f"{value:g}"
            if with_study and (task, a) in TABLE2_OMEGA:
                text += f" (study {TABLE2_OMEGA[(task, a)]:g})"
            cells.append(text)
        table.append([task, *cells])
    split = selection_split(results)
    how = (
        f"highest mean final score on the selection seeds {_seed_text(split[0])}"
        if split is not None
        else "highest mean final score; chosen and scored on the same seeds, so the best value's score is biased "
        "upward (a suite's `select_seeds` avoids this)"
    )
    parts += [
        f"Best `{parameter}` per task and method ({how})"
        + (", beside the study's Table 2" if with_study else "")
        + ":",
        "",
        _markdown_table(header, table),
        "",
    ]
    if split is not None:
        parts += _selected_section(results, selected, split[1], header)
    for task in results.tasks:
        task_rows = [r for r in rows if r["task"] == task]
        if not task_rows:
            continue
        parts += [f"### {task}", ""]
        values = sorted({r["value"] for r in task_rows if r["value"] is not None})
        lines = []
        for label, value in [(f"{results.baseline} (baseline)", None), *[(f"{v:g}", v) for v in values]]:
            cells = []
            for a in algorithms:
                match = [r for r in task_rows if r["algorithm"] == a and r["value"] == value]
                cells.append(
                    "–"
                    if not match
                    else _interval(match[0]["final_mean"], match[0]["final_ci_low"], match[0]["final_ci_high"])
                )
            lines.append([label, *cells])
        parts += [
            _markdown_table([parameter, *header[1:]], lines),
            "",
            f"![{task} sensitivity](curves/sensitivity-{task}.png)",
            "",
        ]
    return parts


def _seed_text(seeds: list[int]) -> str:
    return ", ".join(str(s) for s in seeds)


def _selected_section(
    results: SuiteResults, selected: list[SelectedValue], fresh: list[int], header: list[str]
) -> list[str]:
    """The chosen value against the baseline on seeds the choice never saw."""
    lookup = {(s.task, s.algorithm): s for s in selected}
    algorithms = [a for a in ordered_algorithms(results.algorithms) if any(s.algorithm == a for s in selected)]
    rows = []
    for task in results.tasks:
        cells = []
        for a in algorithms:
            chosen = lookup.get((task, a))
            if chosen is None or chosen.verdict is None:
                cells.append("–")
                continue
            v = chosen.verdict
            cells.append(f"{chosen.value:g}: **{v.label}** ({v.statistic_text()}, n={v.n_candidate}v{v.n_baseline})")
        rows.append([task, *cells])
    family = (
        f"every (task, algorithm) cell; {CONTROL_TEXT[results.verdicts['control']]} at {results.verdicts['alpha']:g}"
    )
    return [
        f"The chosen value against `{results.baseline}` on the fresh seeds {_seed_text(fresh)}, which the choice never "
        f"saw (one family: {family}):",
        "",
        _markdown_table(header, rows),
        "",
    ]


def dirty_text(results: SuiteResults) -> str | None:
    """One line when cells record a checkout with uncommitted changes: their exact code cannot be checked out."""
    dirty = sum(c.dirty for c in results.cells)
    if not dirty:
        return None
    return (
        f"{dirty} of {len(results.cells)} cells ran from a checkout with uncommitted changes (a `-dirty` git commit in "
        "their provenance; cells run since record the sha256 of the diff): their code cannot be checked out exactly"
    )


def _provenance_note(results: SuiteResults) -> list[str]:
    text = dirty_text(results)
    return [] if text is None else [f"_{text}._", ""]


def render_markdown(
    results: SuiteResults,
    cells: list[VerdictCell],
    ranked: list[dict[str, Any]],
    study: list[dict[str, Any]],
    aggregates: list[dict[str, Any]],
    sensitivity: list[dict[str, Any]],
    selected: list[SelectedValue],
) -> str:
    algorithms = ordered_algorithms(results.algorithms)
    parts = [
        f"# Leaderboard: `{results.suite}`",
        "",
        "Generated by `adpo-bench leaderboard` from the result store alone; regenerate, do not edit.",
        "",
        f"Per-seed score: the mean of the last {FINAL_FRACTION:.0%} of a cell's evaluations of its task's metric "
        "("
        + ", ".join(f"{t}: {METRIC_LABELS.get(m, m)}" for t, m in results.metrics.items())
        + "). "
        + rule_text(results),
        "",
    ]
    if results.missing:
        parts += [f"_{results.missing} planned cell(s) have no finished result yet and are left out._", ""]
    parts += _provenance_note(results)
    for arm in [a for a in results.arms if a != results.baseline]:
        parts += [f"## Verdicts: `{arm}` against `{results.baseline}`", ""]
        header = ["task", *[column_name(a, arm) for a in algorithms]]
        rows = [
            [
                task_label(task),
                *[
                    _verdict_text(c)
                    for a in algorithms
                    for c in cells
                    if c.arm == arm and c.task == task and c.algorithm == a
                ],
            ]
            for task in results.tasks
        ]
        parts += [_markdown_table(header, rows), ""]
        if beyond_study(results.tasks):
            parts += [f"{BEYOND_MARK} {BEYOND_NOTE}", ""]
        if arm == "adapg":
            parts += _study_section(results, study)
    parts += _diverged_section(results)
    parts += _aggregate_section(aggregates)
    parts += _sensitivity_section(results, sensitivity, selected)
    parts += ["## Rankings", ""]
    for task in results.tasks:
        task_rows = [r for r in ranked if r["task"] == task]
        if not task_rows:
            continue
        parts += [f"### {task}", ""]
        parts.append(
            _markdown_table(
                [
                    "rank",
                    "method",
                    "final score [95% CI]",
                    "AUC",
                    "pre-trained",
                    "return: pre-trained → final",
                    "seeds",
                ],
                [
                    [
                        str(r["rank"]),
                        r["method"],
                        f"{r['final_mean']:.3f} [{r['final_ci_low']:.3f}, {r['final_ci_high']:.3f}]",
                        f"{r['auc_mean']:.3f}",
                        f"{r['pretrained_mean']:.3f}",
                        f"{r['pretrained_return_mean']:.1f} → {r['final_return_mean']:.1f}",
                        str(r["seeds"]) + (f" ({r['diverged']} diverged)" if r["diverged"] else ""),
                    ]
                    for r in task_rows
                ],
            )
        )
        parts += ["", f"![{task}](curves/{task}.png)", ""]
    parts += [
        "Every number: `scores.csv` (per cell), `rankings.csv`, `verdicts.csv`, `aggregates.csv`"
        + (", `study.csv`" if study else "")
        + (", `sensitivity.csv`" if sensitivity else "")
        + (", `selected.csv`" if selection_split(results) else "")
        + "; wall times, which depend on the machine, in `timings.csv`.",
        "",
    ]
    return "\n".join(parts)


def _previously_written(folder: Path) -> list[Path]:
    """The files the last regeneration wrote, as its manifest lists them (none if it has none)."""
    try:
        listed = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    paths = []
    for entry in listed if isinstance(listed, list) else []:
        try:
            paths.append(inside(folder, entry))
        except (PathEscape, TypeError, AttributeError):
            continue  # a hand-edited manifest names nothing outside the folder
    return paths


def write_leaderboard(store: ResultStore, suite: str, out: str | Path) -> Path:
    """Regenerate the leaderboard of ``suite`` under ``out/suite``; returns that folder."""
    results = collect(store, suite)
    folder = inside(out, suite)
    cells = verdicts(results)
    ranked = rankings(results)
    study = study_rows(cells)
    aggregates = aggregate_rows(results)
    sensitivity = sensitivity_rows(results)
    selected = selected_values(results)
    markdown = render_markdown(results, cells, ranked, study, aggregates, sensitivity, selected)
    written = [folder / "README.md"]
    atomic_write_bytes(written[0], markdown.encode())
    tables: dict[str, tuple[list[dict[str, Any]], Sequence[str]]] = {
        "verdicts": (verdict_rows(cells), VERDICT_COLUMNS),
        "rankings": (ranked, RANKING_COLUMNS),
        "scores": (score_rows(results), SCORE_COLUMNS),
        "aggregates": (aggregates, AGGREGATE_COLUMNS),
        "study": (study, STUDY_COLUMNS),
        "sensitivity": (sensitivity, SENSITIVITY_COLUMNS),
        "selected": (selected_rows(selected), SELECTED_COLUMNS),
        "timings": (timing_rows(results), TIMING_COLUMNS),
    }
    for name, (rows, columns) in tables.items():
        if rows or name not in ("study", "sensitivity", "selected"):
            written.append(folder / f"{name}.csv")
            atomic_write_bytes(written[-1], _csv(rows, columns))
    for task in results.tasks:
        if results.select(task=task):
            written.append(inside(folder, "curves", f"{task}.png"))
            plot_task(results, task, written[-1])
            if sensitivity:
                written.append(inside(folder, "curves", f"sensitivity-{task}.png"))
                plot_sensitivity(results, sensitivity, task, written[-1])
    notes = [note for note in [dirty_text(results)] if note is not None]
    pages = site_pages(store, results, cells, ranked, study, aggregates, rule_text(results), notes)
    written += write_site(folder, pages)
    _record_written(folder, written)
    _write_assets(Path(out) / ASSETS_DIR)
    return folder


def _write_assets(folder: Path) -> None:
    """The site's scripts and style sheet, one copy for every suite's site under the output folder."""
    written = []
    for name, data in sorted(asset_files().items()):
        written.append(folder / name)
        atomic_write_bytes(written[-1], data)
    _record_written(folder, written)


def _record_written(folder: Path, written: list[Path]) -> None:
    """List ``written`` in the folder's manifest and delete what the last one listed and this one does not."""
    stale = [p for p in _previously_written(folder) if p not in written]
    atomic_write_json(folder / MANIFEST, {"files": sorted(str(p.relative_to(folder)) for p in written)})
    for path in stale:
        path.unlink(missing_ok=True)
