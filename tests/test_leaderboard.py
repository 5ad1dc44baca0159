"""Leaderboards from a small fixed store: golden Markdown and CSV, byte-identical regeneration."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from adpo_bench.fileio import append_jsonl, atomic_write_json
from adpo_bench.report.leaderboard import write_leaderboard
from adpo_bench.store.layout import CellDir, ResultStore

GOLDEN = Path(__file__).parent / "golden"
TASKS = {"reach": "normalized_score", "hopper": "normalized_score"}


def _curve(base: float, slope: float, seed: int) -> list[dict]:
    rows = []
    for k in range(5):
        score = base + slope * k + 0.01 * ((seed * 7 + k * 3) % 5)
        rows.append(
            {
                "iteration": 2 * k,
                "env_steps": 1000 * k,
                "eval_return_mean": 100 * score,
                "normalized_score": score,
                "success_rate": None,
                "wall_time": 1.0 + k,
                "env_steps_per_s": None if k == 0 else 500.0,
            }
        )
    return rows


def _write_suite(store: ResultStore, suite: str, arms: dict[str, float], sweep: dict | None = None) -> None:
    records = []
    for task in TASKS:
        for algorithm, offset in (("dppo", 0.0), ("idql", -0.1)):
            for arm, slope in arms.items():
                for seed in range(5):
                    relpath = f"{task}/{algorithm}/{arm}/seed{seed}-000000000000"
                    cell = CellDir(store.suite_dir(suite) / relpath)
                    cell.path.mkdir(parents=True)
                    curve = _curve(0.5 + offset, slope, seed)
                    append_jsonl(cell.curve_jsonl, curve)
                    atomic_write_json(cell.summary_json, {"wall_time_s": 5.0, "mean_env_steps_per_s": 500.0})
                    records.append(
                        {
                            "cell_id": f"{seed:016d}",
                            "relpath": relpath,
                            "algorithm": algorithm,
                            "arm": arm,
                            "task": task,
                            "seed": seed,
                        }
                    )
    store.write_plan(
        suite,
        {
            "suite": suite,
            "baseline": "adamw",
            "arms": list(arms),
            "tasks": list(TASKS),
            "algorithms": ["dppo", "idql"],
            "metrics": TASKS,
            "sweep": sweep,
            "cells": records,
        },
    )


@pytest.fixture
def fixed_store(tmp_path: Path) -> ResultStore:
    store = ResultStore(tmp_path / "results")
    _write_suite(store, "fixed", {"adamw": 0.02, "adapg": 0.05})
    sweep_arms = {"adamw": 0.02, "adapg-omega0.8": 0.01, "adapg-omega1.2": 0.06}
    _write_suite(
        store,
        "sweep",
        sweep_arms,
        {"arm": "adapg", "parameter": "omega", "arms": {"adapg-omega0.8": 0.8, "adapg-omega1.2": 1.2}},
    )
    return store


@pytest.mark.parametrize("suite", ["fixed", "sweep"])
def test_leaderboard_matches_golden_files(fixed_store: ResultStore, tmp_path: Path, suite: str):
    folder = write_leaderboard(fixed_store, suite, tmp_path / "boards")
    golden = GOLDEN / suite
    names = sorted(p.name for p in folder.iterdir() if p.is_file())
    if os.environ.get("ADPO_BENCH_UPDATE_GOLDEN"):
        golden.mkdir(parents=True, exist_ok=True)
        for name in names:
            (golden / name).write_bytes((folder / name).read_bytes())
    assert names == sorted(p.name for p in golden.iterdir())
    for name in names:
        assert (folder / name).read_text() == (golden / name).read_text(), name


def test_regeneration_changes_no_byte(fixed_store: ResultStore, tmp_path: Path):
    first = write_leaderboard(fixed_store, "sweep", tmp_path / "a")
    second = write_leaderboard(fixed_store, "sweep", tmp_path / "b")
    files = sorted(p.relative_to(first) for p in first.rglob("*") if p.is_file())
    assert any(str(f).endswith(".png") for f in files)
    for f in files:
        assert (first / f).read_bytes() == (second / f).read_bytes(), f


def test_the_fixed_store_gives_the_expected_verdicts(fixed_store: ResultStore, tmp_path: Path):
    text = (write_leaderboard(fixed_store, "fixed", tmp_path) / "README.md").read_text()
    # adapg's curves rise faster on every seed: 5v5 with complete separation, Holm over 4 cells
    assert text.count("**above** (PoI 1.00") == 4
    assert "| hopper | above / Y | above / Y |" in text


def test_files_a_regeneration_no_longer_writes_are_removed_and_no_others(fixed_store: ResultStore, tmp_path: Path):
    folder = write_leaderboard(fixed_store, "sweep", tmp_path)
    assert (folder / "sensitivity.csv").exists() and (folder / "curves" / "sensitivity-reach.png").exists()
    (folder / "notes.md").write_text("mine\n")
    (folder / "curves" / "old-task.png").write_bytes(b"mine")
    plan = fixed_store.read_plan("sweep")
    atomic_write_json(fixed_store.plan_json("sweep"), {**plan, "sweep": None})  # the same cells, no longer a sweep
    write_leaderboard(fixed_store, "sweep", tmp_path)
    assert not (folder / "sensitivity.csv").exists() and not (folder / "curves" / "sensitivity-reach.png").exists()
    assert (folder / "curves" / "reach.png").exists()
    assert (folder / "notes.md").read_text() == "mine\n" and (
        folder / "curves" / "old-task.png"
    ).read_bytes() == b"mine"
