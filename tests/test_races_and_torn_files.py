"""Races and torn files: the lock probe takes no lock, a cell is cleared only under its lock, a finished
cell's torn curve is an error naming it, and what a killed atomic write left is removed by the next write."""

from __future__ import annotations

import fcntl
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from adpo_bench.cli import main
from adpo_bench.fileio import CorruptFile, atomic_write_bytes, remove_stale_temporaries
from adpo_bench.store.layout import DONE, PARTIAL, PENDING, RUNNING, CellDir, ResultStore

from .helpers import write_suite


def _error_line(capsys: pytest.CaptureFixture[str]) -> str:
    # a `warning: ...` line (a suite too small to decide, say) may come before the error
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith("warning: ")]
    assert len(err) == 1, err
    assert err[0].startswith("adpo-bench: error: ")
    return err[0]


def _dead_pid() -> int:
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    return int(done.stdout)


def _run_args(tmp_path: Path) -> list[str]:
    suite = write_suite(tmp_path, n_iterations=2)
    results = tmp_path / "r"
    return ["--suite", str(suite), "--results", str(results), "--optimizer", "adamw", "--seeds", "0", "--quiet"]


@pytest.fixture
def done_cell(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[list[str], CellDir]:
    """The arguments of `run` for one tiny cell, and that cell, run to its end."""
    args = _run_args(tmp_path)
    assert main(["run", *args, "--no-leaderboard"]) == 0
    capsys.readouterr()
    (_, cell_dir), *_ = ResultStore(tmp_path / "r").planned_cells("tiny")
    assert cell_dir.status() == DONE
    return args, cell_dir


# --- 5: the lock probe ------------------------------------------------------------------------
def test_probing_a_cells_lock_never_holds_it_against_a_process_starting_the_cell(tmp_path: Path, monkeypatch):
    cell = CellDir(tmp_path / "cell")
    with cell.lock():  # a run before this one: .lock exists and is free
        pass
    starts: list[str] = []
    real_flock = fcntl.flock

    def flock(fh, operation: int) -> None:
        real_flock(fh, operation)
        if operation & fcntl.LOCK_EX and not operation & fcntl.LOCK_UN:
            # at this instant another process starts the cell (flock conflicts between open files of one process)
            with open(cell.lock_file, "a+") as other:
                try:
                    real_flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    real_flock(other, fcntl.LOCK_UN)
                    starts.append("started")
                except BlockingIOError:
                    starts.append("refused")

    monkeypatch.setattr(fcntl, "flock", flock)
    assert cell.status() == PENDING
    assert "refused" not in starts


def test_the_probe_reads_the_holder_a_live_holder_is_running_and_a_killed_one_is_not(tmp_path: Path):
    cell = CellDir(tmp_path / "cell")
    hold = f"from adpo_bench.store.layout import CellDir\nwith CellDir({str(cell.path)!r}).lock():\n"
    holder = subprocess.Popen([sys.executable, "-c", hold + "    print('held', flush=True); input()"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert holder.stdout is not None and holder.stdout.readline() == "held\n"
        assert cell.status() == RUNNING
        assert f"pid {holder.pid} " in cell.lock_file.read_text()
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert cell.lock_file.read_text()  # killed: its line stays, naming a process that is gone
    assert cell.status() == PENDING
    with cell.lock():
        assert cell.status() == RUNNING
    assert cell.lock_file.read_text() == ""  # let go: emptied


def test_a_holder_on_another_host_is_tested_by_the_lock_itself(tmp_path: Path):
    cell = CellDir(tmp_path / "cell")
    cell.path.mkdir()
    cell.lock_file.write_text(f"not-{socket.gethostname()} pid {os.getpid()} since 2030-01-01T00:00:00\n")
    assert cell.status() == PENDING  # nobody holds the flock
    cell.save_checkpoint({"iteration": 1}, [], [])
    assert cell.status() == PARTIAL


# --- 6: clearing a finished cell ------------------------------------------------------------------
def test_a_cell_held_by_another_process_is_not_cleared(done_cell):
    _, cell_dir = done_cell
    before = {p.name: p.read_bytes() for p in cell_dir.path.iterdir() if p.name != ".lock"}
    with cell_dir.lock():  # as a process rerunning the cell would hold it
        assert cell_dir.clear_outcome() is False
        assert {p.name: p.read_bytes() for p in cell_dir.path.iterdir() if p.name != ".lock"} == before
    assert cell_dir.clear_outcome() is True
    assert not cell_dir.summary_json.exists() and not cell_dir.curve_jsonl.exists()
    assert cell_dir.cell_json.exists()


def test_rerun_done_with_a_lock_that_cannot_be_taken_deletes_nothing(done_cell, capsys):
    args, cell_dir = done_cell
    cell_dir.lock_file.unlink()
    cell_dir.lock_file.mkdir()
    before = {p.name: p.read_bytes() for p in cell_dir.path.iterdir() if p.is_file()}
    assert main(["run", *args, "--rerun-done", "--no-leaderboard"]) == 2
    line = _error_line(capsys)
    assert str(cell_dir.lock_file) in line and "cannot serve as the cell's lock file" in line
    assert {p.name: p.read_bytes() for p in cell_dir.path.iterdir() if p.is_file()} == before


# --- 7: a finished cell's torn curve ----------------------------------------------------------------
@pytest.mark.parametrize(
    "damage, reason",
    [
        (lambda text: text[:-7], "torn or garbage row at line 2"),
        (lambda text: text[:-1], "is torn"),
        (lambda text: text.replace("\n", "\ngarbage\n", 1), "torn or garbage row at line 2"),
        (lambda text: text[: text.index("\n") + 1], "holds 1 evaluations, its summary 2"),
        (lambda text: None, "is missing"),
    ],
    ids=["torn-mid-row", "torn-line-end", "garbage", "short", "missing"],
)
def test_a_finished_cell_with_a_damaged_curve_is_an_error_naming_the_cell(done_cell, tmp_path, capsys, damage, reason):
    args, cell_dir = done_cell
    assert len(cell_dir.curve()) == 2  # evaluations at iterations 0 and 2
    damaged = damage(cell_dir.curve_jsonl.read_text())
    if damaged is None:
        cell_dir.curve_jsonl.unlink()
    else:
        cell_dir.curve_jsonl.write_text(damaged)
    with pytest.raises(CorruptFile, match=reason):
        cell_dir.curve()
    results = str(tmp_path / "r")
    assert main(["leaderboard", "--results", results, "--output", str(tmp_path / "boards")]) == 2
    line = _error_line(capsys)
    assert f"cell {cell_dir.path} is finished but its curve.jsonl" in line and reason in line
    assert not (tmp_path / "boards" / "tiny" / "scores.csv").exists()  # nothing scored
    assert main(["status", "--results", results, "-v"]) == 2
    assert str(cell_dir.path) in _error_line(capsys)


def test_a_running_cells_torn_last_row_is_dropped(tmp_path: Path):
    cell = CellDir(tmp_path / "cell")
    cell.save_checkpoint({"iteration": 2}, [{"iteration": 0}, {"iteration": 2}], [])
    with open(cell.curve_jsonl, "a") as fh:
        fh.write('{"iteration": 4, "eval')
    assert cell.curve() == [{"iteration": 0}, {"iteration": 2}]


# --- 8: what a killed atomic write left -------------------------------------------------------------
def test_the_next_write_removes_what_a_killed_writer_of_that_file_left_and_nothing_else(tmp_path: Path):
    dead, alive = _dead_pid(), os.getppid()  # a live process other than this one, which writes it
    stale = [f".plan.json.{dead}.tmp"]
    kept = [f".plan.json.{alive}.tmp", f".notes.md.{dead}.tmp", f".plan.json.{dead}.tmp.bak", ".plan.json.x.tmp"]
    kept += [f"plan.json.{dead}.tmp", f".plan.json.0{dead}.tmp", f".plan.json.{10**12}.tmp"]
    for name in stale + kept:
        (tmp_path / name).write_text("x")
    folder, link = tmp_path / f".plan.json.{_dead_pid()}.tmp", tmp_path / f".plan.json.{_dead_pid()}.tmp"
    folder.mkdir()
    link.symlink_to(tmp_path / "notes.md")
    kept += [folder.name, link.name]
    atomic_write_bytes(tmp_path / "plan.json", b"{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*kept, "plan.json"])
    assert remove_stale_temporaries(tmp_path, of="notes.md") == [tmp_path / f".notes.md.{dead}.tmp"]


def test_run_and_leaderboard_remove_what_a_kill_left_beside_the_plan_and_the_leaderboard(tmp_path: Path, capsys):
    args = _run_args(tmp_path)
    results, boards = tmp_path / "r", tmp_path / "boards"
    assert main(["run", *args, "--leaderboards", str(boards)]) == 0
    dead = _dead_pid()
    left = [
        results / "tiny" / f".plan.json.{dead}.tmp",
        boards / "tiny" / f".README.md.{dead}.tmp",
        boards / "tiny" / f".aggregates.csv.{dead}.tmp",
    ]
    mine = boards / "tiny" / f".my-notes.md.{dead}.tmp"
    for path in [*left, mine]:
        path.write_text("torn")
    assert main(["run", *args, "--leaderboards", str(boards)]) == 0
    assert not any(path.exists() for path in left) and mine.exists()
    for path in left[1:]:
        path.write_text("torn")
    assert main(["leaderboard", "--results", str(results), "--output", str(boards)]) == 0
    assert not any(path.exists() for path in left[1:]) and mine.exists()
