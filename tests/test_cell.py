"""One cell end to end: records, determinism, resume after kill -9, failures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from adpo_bench.algorithms.dppo import DPPO
from adpo_bench.harness.run_cell import run_cell
from adpo_bench.store.layout import DONE, FAILED, PARTIAL

from .helpers import failing_update, kill_mid_run, tiny_cell, without_timing

CURVE_KEYS = {
    "iteration",
    "env_steps",
    "wall_time",
    "eval_return_mean",
    "eval_return_std",
    "success_rate",
    "normalized_score",
    "n_episodes",
    "env_steps_per_s",
}


def test_cell_records_config_curve_and_summary(tmp_path: Path):
    cell, cell_dir = tiny_cell(tmp_path)
    summary = run_cell(cell_dir)
    assert cell_dir.status() == DONE and not cell_dir.checkpoint_pt.exists()
    record = json.loads(cell_dir.cell_json.read_text())
    assert record["cell"]["cell_id"] == cell.cell_id
    assert record["cell"]["config"]["optimizers"]["actor"]["optimizer"] == "adapg"
    assert record["cell"]["config"]["optimizers"]["critic"]["optimizer"] == "adamw"
    assert record["provenance"]["packages"]["torch"]
    curve = cell_dir.curve()
    assert [r["iteration"] for r in curve] == [0, 2, 4]
    assert CURVE_KEYS <= set(curve[0])
    assert [r["env_steps"] for r in curve] == [0, 640, 1280]
    iterations = cell_dir.iterations()
    assert [r["iteration"] for r in iterations] == [1, 2, 3, 4]
    assert all(r["env_steps_per_s"] > 0 and r["grad_steps"] > 0 for r in iterations)
    assert summary["final_return"] == curve[-1]["eval_return_mean"]
    assert summary["pretrained_return"] == curve[0]["eval_return_mean"]


def test_same_seed_same_curve(tmp_path: Path):
    _, first = tiny_cell(tmp_path / "a")
    _, second = tiny_cell(tmp_path / "b")
    _, other_seed = tiny_cell(tmp_path / "c", seed=1)
    for d in (first, second, other_seed):
        run_cell(d)
    assert without_timing(first.curve()) == without_timing(second.curve())
    assert without_timing(first.iterations()) == without_timing(second.iterations())
    assert without_timing(first.curve()) != without_timing(other_seed.curve())


def test_resume_after_kill_matches_an_uninterrupted_run(tmp_path: Path):
    _, reference = tiny_cell(tmp_path / "ref", n_iterations=8)
    run_cell(reference)

    _, cell_dir = tiny_cell(tmp_path / "killed", n_iterations=8)
    kill_mid_run(cell_dir, timeout=120)
    assert cell_dir.status() == PARTIAL
    recorded = cell_dir.curve()
    assert 0 < len(recorded) < 5

    summary = run_cell(cell_dir)
    assert cell_dir.status() == DONE
    assert [r["exact"] for r in summary["resumes"]] == [True]
    assert without_timing(cell_dir.curve()) == without_timing(reference.curve())
    assert without_timing(cell_dir.iterations()) == without_timing(reference.iterations())
    assert cell_dir.curve()[: len(recorded)] == recorded  # nothing recorded before the kill was lost


def test_failed_cell_is_recorded_and_its_checkpoint_kept(tmp_path: Path):
    _, cell_dir = tiny_cell(tmp_path, n_iterations=6)
    with failing_update(DPPO, 3, "loss became NaN"), pytest.raises(FloatingPointError):
        run_cell(cell_dir)
    assert cell_dir.status() == FAILED
    assert "loss became NaN" in cell_dir.failure()["error"]
    assert cell_dir.checkpoint_pt.exists() and len(cell_dir.curve()) == 2
    run_cell(cell_dir)
    assert cell_dir.status() == DONE and cell_dir.failure() is None
