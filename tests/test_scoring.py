"""Scores that cannot mislead: a diverged cell never outranks a finished one, a missing metric is an
error, and a sweep's chosen value is tested on seeds the choice never saw."""

from __future__ import annotations

from pathlib import Path

import pytest

from adpo_bench.cli import main
from adpo_bench.fileio import CorruptFile, append_jsonl, atomic_write_json
from adpo_bench.report.collect import collect
from adpo_bench.report.leaderboard import write_leaderboard
from adpo_bench.report.tables import selected_values, verdicts
from adpo_bench.store.layout import CellDir, ResultStore

TASK = {"score_min": 0.0, "score_max": 100.0}


def _cell(store: ResultStore, suite: str, arm: str, seed: int, values: list[float], metric: str = "normalized_score"):
    relpath = f"halfcheetah/dppo/{arm}/seed{seed}-000000000000"
    cell = CellDir(store.suite_dir(suite) / relpath)
    cell.path.mkdir(parents=True)
    rows = [
        {"iteration": i, "env_steps": 100 * i, "eval_return_mean": 100 * v, metric: v} for i, v in enumerate(values)
    ]
    append_jsonl(cell.curve_jsonl, rows)
    atomic_write_json(cell.summary_json, {"wall_time_s": 1.0, "iterations": len(values) - 1})
    atomic_write_json(cell.cell_json, {"cell": {"config": {"task": TASK}}})
    return {
        "cell_id": f"{arm}{seed}",
        "relpath": relpath,
        "algorithm": "dppo",
        "arm": arm,
        "task": "halfcheetah",
        "seed": seed,
    }, cell


def _plan(store: ResultStore, suite: str, records: list[dict], arms: list[str], sweep: dict | None = None) -> None:
    store.write_plan(
        suite,
        {
            "suite": suite,
            "baseline": "adamw",
            "arms": arms,
            "tasks": ["halfcheetah"],
            "algorithms": ["dppo"],
            "metrics": {"halfcheetah": "normalized_score"},
            "sweep": sweep,
            "cells": records,
        },
    )


def test_a_diverged_cell_never_ranks_above_a_finished_cell_that_scored_lower(tmp_path: Path) -> None:
    store = ResultStore(tmp_path / "r")
    # a finished HalfCheetah cell can end below normalised 0; a cell that diverged after learning well
    finished, _ = _cell(store, "s", "adamw", 0, [0.2, -0.05, -0.1])
    diverging, cell = _cell(store, "s", "adapg", 0, [0.2, 0.6, 0.7, 0.8])
    cell.mark_diverged(
        {"iteration": 4, "quantity": "loss", "value": "nan", "last_evaluation": 3, "unevaluated": [[4, 400]]},
        {"outcome": "diverged"},
    )
    _plan(store, "s", [finished, diverging], ["adamw", "adapg"])
    by_arm = {c.arm: c for c in collect(store, "s").cells}
    assert by_arm["adamw"].final == pytest.approx(-0.1)
    assert by_arm["adapg"].final <= by_arm["adamw"].final and by_arm["adapg"].auc <= by_arm["adamw"].auc
    assert by_arm["adapg"].values[-1] == 0.0  # its curve still shows the floor where it made no evaluation


def test_a_curve_row_without_its_tasks_metric_is_an_error_naming_the_cell_and_the_metric(
    tmp_path: Path, capsys
) -> None:
    store = ResultStore(tmp_path / "r")
    good, _ = _cell(store, "s", "adamw", 0, [0.1, 0.2])
    bad, cell = _cell(store, "s", "adapg", 0, [0.1, 0.2], metric="success_rate")
    _plan(store, "s", [good, bad], ["adamw", "adapg"])
    with pytest.raises(CorruptFile, match="normalized_score") as raised:
        collect(store, "s")
    assert str(cell.path) in str(raised.value)
    assert main(["leaderboard", "--results", str(store.root), "--output", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "normalized_score" in err[0] and "adapg" in err[0]


def test_a_sweep_chooses_on_its_selection_seeds_and_tests_on_the_fresh_ones(tmp_path: Path) -> None:
    store = ResultStore(tmp_path / "r")
    records = []
    # value 1.5 looks best on seeds 0-4 (by luck), value 0.6 is best on seeds 5-9; adamw is flat
    for seed in range(10):
        fresh = seed >= 5
        records.append(_cell(store, "sw", "adamw", seed, [0.1, 0.3 + 0.001 * seed])[0])
        records.append(_cell(store, "sw", "adapg-omega0.6", seed, [0.1, (0.9 if fresh else 0.31) + 0.001 * seed])[0])
        records.append(_cell(store, "sw", "adapg-omega1.5", seed, [0.1, (0.2 if fresh else 0.5) + 0.001 * seed])[0])
    sweep = {
        "arm": "adapg",
        "parameter": "omega",
        "arms": {"adapg-omega0.6": 0.6, "adapg-omega1.5": 1.5},
        "select_seeds": [0, 1, 2, 3, 4],
    }
    _plan(store, "sw", records, ["adamw", "adapg-omega0.6", "adapg-omega1.5"], sweep)
    results = collect(store, "sw")
    (chosen,) = selected_values(results)
    assert chosen.value == 1.5 and chosen.verdict is not None
    assert chosen.verdict.label == "below" and chosen.verdict.n_candidate == 5  # fresh seeds only: no winner's curse
    every_value = [c.verdict for c in verdicts(results) if c.verdict is not None]
    assert {v.control for v in every_value} == {"fwer"} and {v.n_comparisons for v in every_value} == {2}
    readme = (write_leaderboard(store, "sw", tmp_path / "b") / "README.md").read_text()
    assert "on the fresh seeds 5, 6, 7, 8, 9, which the choice never saw" in readme
    assert "1.5: **below**" in readme
