"""The command line: one-line errors with a non-zero exit for bad input, and the everyday commands."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from adpo_bench import registry
from adpo_bench.cli import main
from adpo_bench.specs import CheckpointSpec

from .helpers import write_suite


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("adpo-bench: error: ")
    return err[0]


def test_list(capsys):
    assert main(["list", "optimizers"]) == 0
    out = capsys.readouterr().out
    assert "adapg" in out and "adamw" in out and "adpo-bench" in out


def test_run_all_runs_every_cell_of_the_demo_suite_by_default(tmp_path: Path):
    from adpo_bench.executors.base import Job, OnDone, Outcome
    from adpo_bench.harness.plan import plan
    from adpo_bench.harness.suite import load_suite
    from adpo_bench.store.layout import ResultStore

    submitted: list[Job] = []

    class Recording:  # an executor that takes the jobs and runs none of them
        def __init__(self, workers: int = 1, threads: int | None = None) -> None:
            del workers, threads

        def run(self, jobs: list[Job], on_done: OnDone) -> None:
            submitted.extend(jobs)
            for job in jobs:
                on_done(job, Outcome(True))

    registry.executors.register("recording", Recording)
    try:
        args = ["run", "--all", "--results", str(tmp_path), "--executor", "recording", "--no-leaderboard", "--quiet"]
        assert main(args) == 0
    finally:
        registry.executors.unregister("recording")
    demo = plan(load_suite("demo"))
    assert sorted(job.label for job in submitted) == sorted(cell.label for cell in demo)
    assert ResultStore(tmp_path).read_plan("demo")["suite"] == "demo"
    assert all(job.path.is_relative_to(tmp_path) for job in submitted)


def test_bad_suite_file(tmp_path: Path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[suite]\nname = 'x'\ntasks = 'reach'\nalgorithms = ['dppo']\noptimizers = ['adamw']\n")
    assert main(["run", "--all", "--suite", str(bad), "--results", str(tmp_path / "r")]) == 2
    assert "'tasks' must be a list" in _error_line(capsys)


def test_unknown_name(tmp_path: Path, capsys):
    suite = write_suite(tmp_path)
    suite.write_text(suite.read_text().replace('algorithms = ["dppo"]', 'algorithms = ["dpo"]'))
    assert main(["run", "--all", "--suite", str(suite), "--results", str(tmp_path / "r")]) == 2
    assert "did you mean 'dppo'" in _error_line(capsys)
    assert main(["run", "--suite", str(write_suite(tmp_path)), "--task", "hoper", "--results", str(tmp_path)]) == 2
    assert "not in this suite" in _error_line(capsys)


def test_nothing_selected(tmp_path: Path, capsys):
    assert main(["run", "--suite", str(write_suite(tmp_path))]) == 2
    assert "nothing selected" in _error_line(capsys)


def test_missing_checkpoint(tmp_path: Path, capsys):
    spec = CheckpointSpec("gone", "reach", tmp_path / "gone.safetensors", "0" * 64, "none", "adpo-bench pretrain reach")
    registry.checkpoints.register("gone", spec)
    try:
        suite = write_suite(tmp_path)
        suite.write_text(suite.read_text() + '\n[tasks.reach]\ncheckpoint = "gone"\n')
        code = main(["run", "--all", "--suite", str(suite), "--results", str(tmp_path / "r"), "--quiet"])
    finally:
        registry.checkpoints.unregister("gone")
    assert code == 2 and "gone.safetensors is missing" in _error_line(capsys)
    assert not (tmp_path / "r").exists()


def test_corrupt_checkpoint_is_refused(tmp_path: Path):
    from adpo_bench.checkpoints.io import CheckpointError, load_checkpoint

    good = registry.checkpoints.get("reach-medium-bc")
    copy = tmp_path / "copy.safetensors"
    data = bytearray(good.path.read_bytes())
    data[-10] ^= 0xFF
    copy.write_bytes(bytes(data))
    spec = CheckpointSpec("copy", "reach", copy, good.sha256, good.dataset, good.rebuild)
    with pytest.raises(CheckpointError, match="does not match the registered"):
        load_checkpoint(spec, registry.tasks.get("reach"))


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_unwritable_results(tmp_path: Path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    assert main(["run", "--all", "--suite", str(write_suite(tmp_path)), "--results", str(locked / "r")]) == 2
    assert "not writable" in _error_line(capsys)


def test_results_path_that_is_a_file(tmp_path: Path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main(["run", "--all", "--suite", str(write_suite(tmp_path)), "--results", str(blocker / "r")]) == 2
    assert "not writable" in _error_line(capsys)


def test_run_status_and_leaderboard(tmp_path: Path, capsys):
    suite = write_suite(tmp_path, n_iterations=2)
    results, boards = tmp_path / "results", tmp_path / "boards"
    args = ["--suite", str(suite), "--results", str(results), "--leaderboards", str(boards), "--quiet"]
    assert main(["run", "--all", "--seeds", "0", *args]) == 0
    out = capsys.readouterr().out
    assert "ran 2, failed 0" in out
    assert main(["run", "--all", "--seeds", "0", *args]) == 0
    assert "skipped 2 done" in capsys.readouterr().out
    assert main(["status", "--results", str(results)]) == 0
    assert "tiny: 2 pending, 2 done" in capsys.readouterr().out
    readme = (boards / "tiny" / "README.md").read_bytes()
    assert main(["leaderboard", "--results", str(results), "--output", str(boards)]) == 0
    assert (boards / "tiny" / "README.md").read_bytes() == readme
    assert b"dppo+adapg" in readme


def test_data_make_skips_a_data_set_already_made_and_remakes_a_corrupt_one(tmp_path: Path, capsys):
    assert main(["data", "make", "reach-medium", "--root", str(tmp_path), "--quiet"]) == 0
    first = capsys.readouterr().out
    assert "already made" not in first
    data = next(tmp_path.rglob("main_data.hdf5"))
    made_at = data.stat().st_mtime_ns

    assert main(["data", "make", "reach-medium", "--root", str(tmp_path), "--quiet"]) == 0
    assert "already made" in capsys.readouterr().out
    assert data.stat().st_mtime_ns == made_at

    with data.open("r+b") as f:
        f.seek(-16, os.SEEK_END)
        tail = f.read(16)
        f.seek(-16, os.SEEK_END)
        f.write(bytes(b ^ 0xFF for b in tail))
    assert main(["data", "make", "reach-medium", "--root", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "already made" not in out
    assert out.splitlines()[-1] == first.splitlines()[-1]  # remade, deterministically
