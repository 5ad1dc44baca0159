"""Stores from many machines made one: ``adpo-bench merge --results A --results B --into C``.

The rule, cell by cell of every suite's plan (only finished cells, done or diverged, are taken):

* a cell id that one store holds is copied as it is;
* the same cell id in two stores is one cell when its outcome (``curve.jsonl`` less its timings, and
  ``diverged.json`` where it diverged) is the same and it ran under the same code (package version
  and git commit of its provenance); the first store's copy is kept;
* the same cell id with a different outcome is an error naming both copies; with the same outcome
  but another code version it is an error too: results of different code are kept apart (merge
  them into separate stores), never pooled under one id.

A suite's plans must agree on everything but their cells (the cells are the union). Nothing is
deleted; every file is written atomically, the plan last, so a kill leaves a store the next merge
completes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from adpo_bench.fileio import atomic_write_bytes, atomic_write_json
from adpo_bench.store.layout import CURVE_TIMINGS, FINISHED, RECORD_FILES, CellDir, ResultStore

PLAN_HEADER_SKIP = ("cells", "source")


class MergeConflict(ValueError):
    """Two stores disagree about one cell or one suite; the message names both."""


@dataclass
class MergeReport:
    copied: int = 0
    same: int = 0
    unfinished: int = 0
    suites: list[str] = field(default_factory=list)


def code_version(cell_dir: CellDir) -> tuple[str | None, str | None]:
    """(adpo-bench version, git commit) of the code that ran the cell, from its provenance."""
    provenance = cell_dir.read_cell().get("provenance", {})
    packages = provenance.get("packages", {}) if isinstance(provenance, dict) else {}
    return packages.get("adpo-bench"), provenance.get("git_commit") if isinstance(provenance, dict) else None


def untimed(curve: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """A curve's rows without the fields that depend on the machine (wall time, steps per second)."""
    return [{k: v for k, v in row.items() if k not in CURVE_TIMINGS} for row in curve]


def _outcome(cell_dir: CellDir) -> tuple[list[dict[str, Any]], bytes | None]:
    return untimed(cell_dir.curve()), _read(cell_dir.diverged_json)


def _read(path: Path) -> bytes | None:
    return path.read_bytes() if path.exists() else None


def _header(plan: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in plan.items() if k not in PLAN_HEADER_SKIP}


def _check_same_cell(kept: CellDir, incoming: CellDir) -> None:
    if _outcome(kept) != _outcome(incoming):
        raise MergeConflict(
            f"cell {incoming.path.name} has different results in {kept.path} and {incoming.path} (curve.jsonl or "
            "diverged.json differ): keep one of them"
        )
    if code_version(kept) != code_version(incoming):
        raise MergeConflict(
            f"cell {incoming.path.name} was run by different code in {kept.path} {code_version(kept)} and "
            f"{incoming.path} {code_version(incoming)}: results of different code are kept apart, merge them into "
            "separate stores"
        )


def _copy_cell(source: CellDir, target: CellDir) -> None:
    if target.checkpoint_pt.exists() or target.previous_pt.exists():
        raise MergeConflict(
            f"cell {target.path} is part-run in the target store: finish it (`adpo-bench run`) or move it away first"
        )
    for name in RECORD_FILES:
        if name == "summary.json":
            continue
        data = _read(source.path / name)
        if data is not None:
            atomic_write_bytes(target.path / name, data)
    atomic_write_bytes(target.summary_json, source.summary_json.read_bytes())  # the done marker, last


def _merged_plan(suite: str, plans: list[tuple[Path, dict[str, Any]]]) -> dict[str, Any]:
    (first_path, first), *rest = plans
    for path, plan in rest:
        if _header(plan) != _header(first):
            raise MergeConflict(
                f"suite {suite!r} was planned differently in {first_path} and {path} (baseline, arms, tasks, "
                "algorithms, metrics, sweep or verdicts differ): merge them into separate stores"
            )
    cells: dict[str, dict[str, Any]] = {}
    for _, plan in plans:
        for record in plan["cells"]:
            cells.setdefault(record["cell_id"], record)
    return {**first, "cells": list(cells.values())}


def merge_stores(sources: list[ResultStore], into: ResultStore) -> MergeReport:
    """Copy every finished cell of ``sources`` into ``into`` by the rule above."""
    report = MergeReport()
    into.check_writable()
    suites = sorted({suite for store in [into, *sources] for suite in store.suites()})
    for suite in suites:
        plans: list[tuple[Path, dict[str, Any]]] = []
        for store in [into, *sources]:
            plan = store.read_plan(suite)
            if plan is not None:
                plans.append((store.plan_json(suite), plan))
        merged = _merged_plan(suite, plans)
        for store in sources:
            for record, cell_dir in store.planned_cells(suite):
                if cell_dir.status() not in FINISHED:
                    report.unfinished += 1
                    continue
                target = into.cell_dir(suite, record["relpath"])
                if target.summary_json.exists():
                    _check_same_cell(target, cell_dir)
                    report.same += 1
                    continue
                target.path.mkdir(parents=True, exist_ok=True)
                with target.lock():
                    _copy_cell(cell_dir, target)
                report.copied += 1
        atomic_write_json(into.plan_json(suite), merged)
        report.suites.append(suite)
    return report
