"""The loggers researchers use: TensorBoard and Weights & Biases, read back with their own tools."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from adpo_bench import registry
from adpo_bench.cli import main
from adpo_bench.harness.run_cell import run_cell
from adpo_bench.loggers import FOLDER, LOGGERS_ENV, LoggerRun
from adpo_bench.store.layout import CellDir, ResultStore

from .helpers import kill_mid_run, tiny_cell, write_suite

event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")


def _scalars(folder: Path) -> dict[str, list[tuple[int, float]]]:
    accumulator = event_accumulator.EventAccumulator(str(folder))
    accumulator.Reload()
    return {tag: [(e.step, e.value) for e in accumulator.Scalars(tag)] for tag in accumulator.Tags()["scalars"]}


def _events(path: Path) -> list[Any]:
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader

    return list(EventFileLoader(str(path)).Load())


def _rows(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _assert_logged(cell_dir: CellDir) -> None:
    scalars = _scalars(cell_dir.path / FOLDER / "tensorboard")
    iterations = _rows(cell_dir.iterations_jsonl)
    curve = _rows(cell_dir.curve_jsonl)
    loss = next(k for k in iterations[0] if k.endswith("loss"))
    assert [s for s, _ in scalars[f"train/{loss}"]] == [r["iteration"] for r in iterations]  # each step once
    assert [v for _, v in scalars[f"train/{loss}"]] == pytest.approx([r[loss] for r in iterations], rel=1e-6)
    assert [s for s, _ in scalars["eval/normalized_score"]] == [r["iteration"] for r in curve]
    assert [v for _, v in scalars["eval/normalized_score"]] == pytest.approx([r["normalized_score"] for r in curve])


def _cell(results: Path) -> CellDir:
    ((_, cell_dir),) = [c for c in ResultStore(results).planned_cells("tiny") if c[1].summary_json.exists()]
    return cell_dir


def test_a_cell_logs_every_iteration_and_evaluation_to_tensorboard(tmp_path: Path, capsys) -> None:
    suite = write_suite(tmp_path, n_iterations=4)
    args = ["run", "--suite", str(suite), "--optimizer", "adapg", "--seeds", "0", "--results", str(tmp_path / "r")]
    assert main([*args, "--quiet", "--no-leaderboard", "--logger", "tensorboard"]) == 0
    _assert_logged(_cell(tmp_path / "r"))


def test_a_resumed_cell_logs_no_step_twice(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(LOGGERS_ENV, "tensorboard")
    _, cell_dir = tiny_cell(tmp_path, n_iterations=8)
    kill_mid_run(cell_dir, after_iterations=5)  # past the checkpoint at iteration 4: steps 5.. are logged twice
    assert not cell_dir.summary_json.exists()
    run_cell(cell_dir, threads=1)
    _assert_logged(cell_dir)
    # what makes TensorBoard drop the killed run's steps from 5 on: the resumed writer's session start there
    events = [e for path in sorted((cell_dir.path / FOLDER / "tensorboard").iterdir()) for e in _events(path)]
    starts = [e.step for e in events if e.HasField("session_log") and e.session_log.status == e.session_log.START]
    assert starts == [5]


class Broken:
    def __init__(self, run: LoggerRun) -> None:
        self.calls = 0

    def log(self, prefix: str, row: dict[str, Any], step: int) -> None:
        raise ConnectionError("the dashboard is down")

    def close(self) -> None:
        pass


def test_a_failing_logger_is_reported_once_and_never_fails_the_cell(tmp_path: Path, capsys) -> None:
    registry.loggers.register("broken-test", Broken)
    try:
        suite = write_suite(tmp_path, n_iterations=4)
        args = ["run", "--suite", str(suite), "--optimizer", "adamw", "--seeds", "0", "--results", str(tmp_path / "r")]
        assert main([*args, "--quiet", "--no-leaderboard", "--logger", "broken-test", "--workers", "1"]) == 0
    finally:
        registry.loggers.unregister("broken-test")
    err = capsys.readouterr().err
    assert err.count("logger 'broken-test' failed (ConnectionError: the dashboard is down)") == 1
    assert _cell(tmp_path / "r").status() == "done"


def test_an_unknown_logger_is_a_one_line_error_before_anything_runs(tmp_path: Path, capsys) -> None:
    suite = write_suite(tmp_path, n_iterations=2)
    assert main(["run", "--suite", str(suite), "--all", "--results", str(tmp_path / "r"), "--logger", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0]
    assert not (tmp_path / "r").exists()


def test_wandb_records_the_cell_as_an_offline_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    suite = write_suite(tmp_path, n_iterations=2)
    args = ["run", "--suite", str(suite), "--optimizer", "adamw", "--seeds", "0", "--results", str(tmp_path / "r")]
    assert main([*args, "--quiet", "--no-leaderboard", "--logger", "wandb", "--workers", "1"]) == 0
    cell_dir = _cell(tmp_path / "r")
    cell_id = json.loads(cell_dir.cell_json.read_text())["cell"]["cell_id"]
    (log,) = (cell_dir.path / FOLDER / "wandb").rglob(f"run-{cell_id}.wandb")  # the run's id is the cell's
    data = log.read_bytes()
    assert b"tiny/reach/dppo/adamw/seed0" in data  # its name
    assert b"train/pg_loss" in data and b"eval/normalized_score" in data and b"actor_lr" in data  # rows, config


def test_a_runs_loggers_end_with_the_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import os

    monkeypatch.delenv(LOGGERS_ENV, raising=False)
    suite = write_suite(tmp_path, n_iterations=2)
    args = ["run", "--suite", str(suite), "--optimizer", "adamw", "--seeds", "0", "--results", str(tmp_path / "r")]
    assert main([*args, "--quiet", "--no-leaderboard", "--logger", "tensorboard"]) == 0
    assert LOGGERS_ENV not in os.environ  # a later run in this process (or a test) logs nothing unasked
