"""The leaderboard site: static HTML pages beside the Markdown, a pure function of the store.

``<out>/<suite>/site/`` holds ``index.html`` (the verdict tables coloured by verdict, each cell's
statistic on hover, and the side-by-side with the study's Table 1), ``rankings.html`` (per task, the
methods by final score with 95 % intervals, and the aggregates), ``curves-<task>.html`` (per
algorithm, each arm's mean ± std band over seeds, each seed's line on demand from the legend),
``cells.html`` (every cell) and ``cells/<task>/<algorithm>/<arm>/seed<seed>.html`` (one cell: its resolved config from
``cell.json``, the provenance the store records, its summary and its own curve).

The scripts and the style sheet are one copy for every suite under the output folder, in
``<out>/_site_assets/`` (plotly.min.js from the installed ``plotly`` package, about 4.8 MB, and the
site's own ``site.js`` and ``site.css``), referenced by relative paths: the output folder opens from
the file system with no network. ``_site_assets`` can never be a suite's name (names start with a
letter or a digit).
"""

from __future__ import annotations

import importlib.resources
import re
from pathlib import Path
from typing import Any

from adpo_bench.fileio import atomic_write_bytes
from adpo_bench.names import inside
from adpo_bench.report import figures as fig
from adpo_bench.report.collect import CellResult, SuiteResults
from adpo_bench.report.html import Html, esc, join, json_script, link, pretty_json, table, tag, text
from adpo_bench.report.study import BEYOND_MARK, BEYOND_NOTE, beyond_study, task_label
from adpo_bench.report.tables import VerdictCell, column_name, ordered_algorithms
from adpo_bench.store.layout import CellDir, ResultStore

SITE_DIR = "site"
ASSETS_DIR = "_site_assets"
SITE_ASSETS = ("site.css", "site.js")  # shipped in adpo_bench/report/site_assets/
PLOTLY_JS = "plotly.min.js"
Page = tuple[str, bytes]  # (path inside the site folder, its bytes)
CellKey = tuple[str, str, str, int]  # (task, algorithm, arm, seed): one cell of a plan
CELL_DEPTH = 4  # cells/<task>/<algorithm>/<arm>/
# summary.json's numbers that differ between two runs agreeing on every other byte: they stay in timings.csv
MACHINE_TIMINGS = ("wall_time_s", "mean_env_steps_per_s")


def cell_key(cell: CellResult) -> CellKey:
    return cell.task, cell.algorithm, cell.arm, cell.seed


def cell_path(cell: CellResult) -> str:
    """A cell's page inside the site folder; its (task, algorithm, arm, seed) is unique in a plan."""
    return f"cells/{cell.task}/{cell.algorithm}/{cell.arm}/seed{cell.seed}.html"


def asset_files() -> dict[str, bytes]:
    """Every file of ``<out>/_site_assets/``, by name."""
    files = {
        name: (importlib.resources.files("adpo_bench.report") / "site_assets" / name).read_bytes()
        for name in SITE_ASSETS
    }
    files[PLOTLY_JS] = (importlib.resources.files("plotly") / "package_data" / PLOTLY_JS).read_bytes()
    return files


def _page(title: str, body: Html, depth: int, nav: Html, figures: list[dict[str, Any]] | None = None) -> bytes:
    """A whole page ``depth`` folders below the site folder; with figures, Plotly and the site script."""
    assets = "../" * (depth + 2) + ASSETS_DIR + "/"
    scripts = ""
    if figures:
        scripts = join(
            [
                tag("script", attributes={"src": assets + PLOTLY_JS}),
                json_script("figures", {"config": fig.CONFIG, "figures": figures}),
                tag("script", attributes={"src": assets + "site.js"}),
            ],
            "\n",
        )
    head = join(
        [
            Html('<meta charset="utf-8">'),
            Html('<meta name="viewport" content="width=device-width, initial-scale=1">'),
            Html('<link rel="icon" href="data:,">'),
            text("title", title),
            Html(f'<link rel="stylesheet" href="{esc(assets + "site.css")}">'),
        ],
        "\n",
    )
    lines = ["<!DOCTYPE html>", '<html lang="en">', "<head>", head, "</head>", "<body>", nav, "<main>", body, "</main>"]
    lines += [scripts, "</body>", "</html>", ""]
    return "\n".join(lines).encode()


def _nav(results: SuiteResults, depth: int) -> Html:
    up = "../" * depth
    items = [link(up + "index.html", "verdicts"), link(up + "rankings.html", "rankings")]
    items += [link(up + f"curves-{task}.html", f"curves: {task}") for task in _plotted_tasks(results)]
    items.append(link(up + "cells.html", "cells"))
    return tag("nav", text("strong", f"adpo-bench leaderboard: {results.suite}"), *items)


def _plotted_tasks(results: SuiteResults) -> list[str]:
    return [task for task in results.tasks if results.select(task=task)]


def _verdict_cell(cell: VerdictCell | None, href: str) -> Html:
    """A coloured cell: the label, with the statistic and seed counts on hover."""
    if cell is None or cell.verdict is None:
        return text(
            "td", "no data", {"class": "v-none", "data-label": "no data", "title": "a side has no finished seed"}
        )
    v = cell.verdict
    hover = f"{v.statistic_text()}, n={v.n_candidate}v{v.n_baseline}"
    label = link(href, v.label)
    return tag(
        "td", label, attributes={"class": "v-" + v.label.replace(" ", "-"), "data-label": v.label, "title": hover}
    )


def _verdict_table(results: SuiteResults, cells: list[VerdictCell], arm: str) -> Html:
    algorithms = ordered_algorithms(results.algorithms)
    lookup = {(c.task, c.algorithm): c for c in cells if c.arm == arm}
    rows = [
        [
            text("th", task_label(task)),
            *(_verdict_cell(lookup.get((task, a)), f"curves-{task}.html#curve-{a}") for a in algorithms),
        ]
        for task in results.tasks
    ]
    return table(["task", *(column_name(a, arm) for a in algorithms)], rows, {"class": "verdicts", "data-arm": arm})


def _study_table(results: SuiteResults, study: list[dict[str, Any]]) -> Html:
    algorithms = ordered_algorithms(results.algorithms)
    lookup = {(r["task"], r["algorithm"]): r for r in study}
    rows = []
    for task in results.tasks:
        row = [text("th", task)]
        for a in algorithms:
            r = lookup.get((task, a))
            if r is None:
                row.append(text("td", "–", {"class": "v-none"}))
                continue
            agree = {True: "agree", False: "disagree", None: "no data"}[r["agree"]]
            row.append(
                text(
                    "td",
                    f"{r['ours']} / {r['study']}",
                    {
                        "class": f"s-{agree.replace(' ', '-')}",
                        "title": f"ours: {r['ours']}; the study: {r['study_label']}",
                    },
                )
            )
        rows.append(row)
    agreeing = [r["agree"] for r in study if r["agree"] is not None]
    return join(
        [
            text("h3", "Beside the study's Table 1"),
            text(
                "p",
                "Each cell: our verdict / the study's mark (Y = above, -- = on par, read from its curves; "
                f"– where the study has no such task). {sum(agreeing)} of {len(agreeing)} comparable cells agree.",
            ),
            table(["task", *(column_name(a, "adapg") for a in algorithms)], rows, {"class": "study"}),
        ],
        "\n",
    )


def _emphasis(markdown: str) -> Html:
    """Escaped text with Markdown's ``*word*`` as emphasis."""
    return Html(re.sub(r"\*([^*]+)\*", r"<em>\1</em>", esc(markdown)))


def index_page(
    results: SuiteResults, cells: list[VerdictCell], study: list[dict[str, Any]], rule: str, notes: list[str]
) -> Page:
    parts = [text("h1", f"Leaderboard: {results.suite}"), tag("p", _emphasis(rule), attributes={"class": "rule"})]
    if results.missing:
        parts.append(text("p", f"{results.missing} planned cell(s) have no finished result yet and are left out."))
    parts += [text("p", note, {"class": "note"}) for note in notes]
    legend = join(
        text("span", label, {"class": f"v-{label.replace(' ', '-')} key"})
        for label in ("above", "on par", "below", "insufficient", "no data")
    )
    parts.append(tag("p", esc("Colour: the verdict; hover over a cell for its statistic. "), legend))
    for arm in [a for a in results.arms if a != results.baseline]:
        parts += [text("h2", f"Verdicts: {arm} against {results.baseline}"), _verdict_table(results, cells, arm)]
        if beyond_study(results.tasks):
            parts.append(text("p", f"{BEYOND_MARK} {BEYOND_NOTE}"))
        if arm == "adapg" and study:
            parts.append(_study_table(results, study))
    diverged = [c for c in results.cells if c.diverged is not None]
    if diverged:
        parts.append(text("p", f"{len(diverged)} cell(s) diverged; see the cells page."))
    return "index.html", _page(f"{results.suite}: verdicts", join(parts, "\n"), 0, _nav(results, 0))


def _interval(mean: float | None, low: float | None, high: float | None) -> str:
    return "–" if mean is None or low is None or high is None else f"{mean:.3f} [{low:.3f}, {high:.3f}]"


def _ranking_table(rows: list[dict[str, Any]]) -> Html:
    body = [
        [
            text("td", r["rank"]),
            text("td", r["method"]),
            text("td", _interval(r["final_mean"], r["final_ci_low"], r["final_ci_high"])),
            text("td", f"{r['auc_mean']:.3f}"),
            text("td", f"{r['pretrained_mean']:.3f}"),
            text("td", f"{r['pretrained_return_mean']:.1f} → {r['final_return_mean']:.1f}"),
            text("td", str(r["seeds"]) + (f" ({r['diverged']} diverged)" if r["diverged"] else "")),
        ]
        for r in rows
    ]
    header = ["rank", "method", "final score [95% CI]", "AUC", "pre-trained", "return: pre-trained → final", "seeds"]
    return table(header, body, {"class": "rankings"})


def _aggregate_table(rows: list[dict[str, Any]]) -> Html:
    body = [
        [
            text("td", r["method"]),
            text("td", r["tasks"]),
            text("td", r["runs"]),
            text("td", _interval(r["iqm"], r["iqm_ci_low"], r["iqm_ci_high"])),
            text("td", _interval(r["avg_poi"], r["avg_poi_ci_low"], r["avg_poi_ci_high"])),
        ]
        for r in rows
    ]
    header = ["method", "tasks", "runs", "IQM [95% CI]", "average PoI vs baseline [95% CI]"]
    return table(header, body, {"class": "aggregates"})


def rankings_page(results: SuiteResults, ranked: list[dict[str, Any]], aggregates: list[dict[str, Any]]) -> Page:
    parts = [text("h1", f"Rankings: {results.suite}")]
    figures = []
    for task in results.tasks:
        rows = [r for r in ranked if r["task"] == task]
        if not rows:
            continue
        figure = fig.ranking_figure(task, fig.metric_label(results, task), rows)
        figures.append(figure)
        parts += [
            tag("h2", esc(task), attributes={"id": f"task-{task}"}),
            _ranking_table(rows),
            tag("div", attributes={"id": figure["id"], "class": "figure"}),
        ]
    if aggregates:
        parts += [
            text("h2", "Aggregate over tasks"),
            text(
                "p",
                "IQM of the per-seed final scores pooled over tasks, and the candidate's probability of improvement "
                "over the baseline averaged over tasks; 95 % intervals from a bootstrap stratified by task.",
            ),
            _aggregate_table(aggregates),
        ]
    return "rankings.html", _page(f"{results.suite}: rankings", join(parts, "\n"), 0, _nav(results, 0), figures)


def curves_page(results: SuiteResults, task: str) -> Page:
    figures = fig.task_figures(results, task, cell_path)
    parts = [
        text("h1", f"Learning curves: {results.suite}, {task}"),
        text(
            "p",
            "Each arm: the mean over seeds with a ±1 std band. The legend shows each seed's own line on demand: "
            "click a seed to show or hide it, its group's title for all of them; click a seed's line for its cell.",
        ),
        *(tag("div", attributes={"id": f["id"], "class": "figure"}) for f in figures),
    ]
    return f"curves-{task}.html", _page(f"{results.suite}: {task}", join(parts, "\n"), 0, _nav(results, 0), figures)


def _outcome(cell: CellResult) -> str:
    return "finished" if cell.diverged is None else f"diverged at iteration {cell.diverged.get('iteration')}"


def sorted_cells(results: SuiteResults) -> list[CellResult]:
    return sorted(results.cells, key=lambda c: (c.task, c.algorithm, c.arm, c.seed, c.cell_id))


def cells_page(results: SuiteResults) -> Page:
    rows = [
        [
            text("td", c.task),
            text("td", c.algorithm),
            text("td", c.arm),
            text("td", c.seed),
            tag("td", link(cell_path(c), c.cell_id)),
            text("td", _outcome(c)),
            text("td", f"{c.final:.4g}"),
            text("td", f"{c.auc:.4g}"),
        ]
        for c in sorted_cells(results)
    ]
    body = join(
        [
            text("h1", f"Cells: {results.suite}"),
            table(["task", "algorithm", "arm", "seed", "cell", "outcome", "final", "AUC"], rows, {"class": "cells"}),
        ],
        "\n",
    )
    return "cells.html", _page(f"{results.suite}: cells", body, 0, _nav(results, 0))


def _key_values(rows: list[tuple[str, Any]], attributes: dict[str, str] | None = None) -> Html:
    """A two-column table without a header: name, value (– for a value the store does not have)."""
    body = (tag("tr", text("th", k), text("td", "–" if v is None else v)) for k, v in rows)
    return tag("table", tag("tbody", *body), attributes=attributes)


def _plugin_rows(provenance: dict[str, Any]) -> list[list[Html]]:
    plugins = provenance.get("plugins") or {}
    entries = [(kind, plugins[kind]) for kind in ("algorithm", "task", "checkpoint") if kind in plugins]
    entries += [("optimizer", p) for p in plugins.get("optimizers") or []]
    return [
        [
            text("td", kind),
            *(
                text("td", "–" if entry.get(k) is None else entry.get(k))
                for k in ("name", "distribution", "version", "entry_point")
            ),
        ]
        for kind, entry in entries
        if isinstance(entry, dict)
    ]


def _mapping(record: dict[str, Any], key: str) -> list[tuple[str, Any]]:
    value = record.get(key)
    return list(value.items()) if isinstance(value, dict) else []


def _provenance(record: dict[str, Any], summary: dict[str, Any]) -> Html:
    """What the store records of where the cell came from; absent fields show as –."""
    cell = record.get("cell") or {}
    provenance = record.get("provenance") or {}
    checkpoint = (cell.get("config") or {}).get("checkpoint") or {}
    execution = cell.get("execution") or {}
    host = provenance.get("host") or {}
    facts = [
        ("checkpoint", checkpoint.get("name")),
        ("checkpoint sha256", checkpoint.get("sha256")),
        ("torch threads", summary.get("torch_threads")),
        ("device", execution.get("device")),
        ("workers", execution.get("workers")),
        ("env workers", execution.get("env_workers")),
        ("git commit", provenance.get("git_commit")),
        ("git diff sha256", provenance.get("git_diff_sha256")),
        ("python", provenance.get("python")),
        ("host", " ".join(str(host[k]) for k in ("name", "machine") if k in host) or None),
        ("host CPUs", host.get("cpus")),
    ]
    packages = sorted((provenance.get("packages") or {}).items())
    maths = [
        (k, v if isinstance(v, str | int | float) else pretty_json(v)) for k, v in sorted(_mapping(provenance, "math"))
    ]
    return join(
        [
            text("h2", "Provenance"),
            _key_values(facts, {"class": "provenance"}),
            text("h3", "Plugins"),
            table(
                ["kind", "name", "distribution", "version", "entry point"],
                _plugin_rows(provenance),
                {"class": "plugins"},
            ),
            text("h3", "Packages"),
            _key_values(packages, {"class": "packages"}),
            *(
                [text("h3", "Floating point: CPU and math libraries"), _key_values(maths, {"class": "math"})]
                if maths
                else []
            ),
        ],
        "\n",
    )


def cell_page(results: SuiteResults, cell: CellResult, record: dict[str, Any] | None) -> Page:
    summary = cell.summary
    facts = [
        ("task", cell.task),
        ("algorithm", cell.algorithm),
        ("arm", cell.arm),
        ("seed", cell.seed),
        ("cell id", cell.cell_id),
        ("outcome", _outcome(cell)),
        ("checkout", "with uncommitted changes (its code cannot be checked out exactly)" if cell.dirty else "clean"),
        ("final score", f"{cell.final:.6g}"),
        ("AUC", f"{cell.auc:.6g}"),
        ("pre-trained score", f"{cell.pretrained:.6g}"),
        ("iterations", summary.get("iterations")),
        ("env steps", cell.steps[-1]),
    ]
    figure = fig.cell_figure(results, cell)
    parts = [
        text("h1", f"{cell.task} / {cell.algorithm} / {cell.arm} / seed {cell.seed}"),
        _key_values(facts, {"class": "facts"}),
        tag("div", attributes={"id": figure["id"], "class": "figure"}),
    ]
    if cell.diverged is not None:
        parts += [text("h2", "Divergence"), text("pre", pretty_json(cell.diverged), {"id": "divergence"})]
    if record is None:
        parts.append(text("p", "The store holds no cell.json for this cell: no config or provenance to show."))
    else:
        parts += [
            _provenance(record, summary),
            text("h2", "Resolved config (cell.json)"),
            text("pre", pretty_json(record.get("cell")), {"id": "config"}),
        ]
    untimed = {k: v for k, v in summary.items() if k not in MACHINE_TIMINGS}
    parts += [
        text("h2", "Summary (summary.json)"),
        text("p", f"Without {', '.join(MACHINE_TIMINGS)}, which depend on the machine: see timings.csv."),
        text("pre", pretty_json(untimed), {"id": "summary"}),
    ]
    title = f"{results.suite}: {cell.task} {cell.algorithm}+{cell.arm} seed {cell.seed}"
    return cell_path(cell), _page(title, join(parts, "\n"), CELL_DEPTH, _nav(results, CELL_DEPTH), [figure])


def _cell_folders(store: ResultStore, suite: str) -> dict[CellKey, CellDir]:
    return {
        (record["task"], record["algorithm"], record["arm"], record["seed"]): cell_dir
        for record, cell_dir in store.planned_cells(suite)
    }


def _read_record(cell_dir: CellDir | None) -> dict[str, Any] | None:
    """The cell's cell.json; None where the store has none (a corrupt one is the store's error)."""
    if cell_dir is None or not cell_dir.cell_json.exists():
        return None
    return cell_dir.read_cell()


def site_pages(
    store: ResultStore,
    results: SuiteResults,
    cells: list[VerdictCell],
    ranked: list[dict[str, Any]],
    study: list[dict[str, Any]],
    aggregates: list[dict[str, Any]],
    rule: str,
    notes: list[str],
) -> list[Page]:
    """Every page of the site; ``rule`` says how verdicts are decided, ``notes`` what else the index must say."""
    pages = [
        index_page(results, cells, study, rule, notes),
        rankings_page(results, ranked, aggregates),
        cells_page(results),
    ]
    pages += [curves_page(results, task) for task in _plotted_tasks(results)]
    folders = _cell_folders(store, results.suite)
    pages += [cell_page(results, c, _read_record(folders.get(cell_key(c)))) for c in sorted_cells(results)]
    return pages


def write_site(folder: Path, pages: list[Page]) -> list[Path]:
    """Write the pages under ``folder/site``; returns the paths written."""
    written = []
    for name, data in pages:
        path = inside(folder, SITE_DIR, name)
        atomic_write_bytes(path, data)
        written.append(path)
    return written
