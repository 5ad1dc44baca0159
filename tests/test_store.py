"""The store's files stay consistent: torn appends are dropped, logs never run ahead of checkpoints."""

from __future__ import annotations

from pathlib import Path

from adpo_bench.fileio import append_jsonl, read_jsonl, sync_jsonl
from adpo_bench.store.layout import DONE, FAILED, PARTIAL, PENDING, RUNNING, CellDir


def test_torn_last_line_is_dropped(tmp_path: Path):
    path = tmp_path / "curve.jsonl"
    append_jsonl(path, [{"a": 1}, {"a": 2}])
    with open(path, "a") as fh:
        fh.write('{"a": 3, "b"')
    assert read_jsonl(path) == [{"a": 1}, {"a": 2}]


def test_sync_appends_to_a_clean_prefix_and_rewrites_otherwise(tmp_path: Path):
    path = tmp_path / "log.jsonl"
    rows = [{"i": i} for i in range(4)]
    sync_jsonl(path, rows[:2])
    inode = path.stat().st_ino
    sync_jsonl(path, rows)
    assert read_jsonl(path) == rows and path.stat().st_ino == inode  # appended in place
    with open(path, "a") as fh:
        fh.write('{"i": 4')
    sync_jsonl(path, rows)
    assert path.read_text().count("\n") == 4 and read_jsonl(path) == rows
    append_jsonl(path, [{"i": 99}])
    sync_jsonl(path, rows[:3])  # rows beyond the checkpoint are removed
    assert read_jsonl(path) == rows[:3]


def test_checkpoint_then_logs(tmp_path: Path):
    cell = CellDir(tmp_path / "cell")
    cell.path.mkdir()
    curve = [{"iteration": 0}, {"iteration": 2}]
    cell.save_checkpoint({"iteration": 2}, curve, [{"iteration": 1}, {"iteration": 2}])
    assert cell.curve() == curve
    append_jsonl(cell.curve_jsonl, [{"iteration": 4}])  # as if killed after appending, before checkpointing
    state = cell.load_checkpoint()
    assert state["iteration"] == 2 and cell.curve() == curve


def test_status_lifecycle(tmp_path: Path):
    cell = CellDir(tmp_path / "cell")
    assert cell.status() == PENDING
    with cell.lock():
        assert cell.status() == RUNNING
    cell.save_checkpoint({"iteration": 1}, [], [])
    assert cell.status() == PARTIAL
    cell.mark_failed({"error": "x"})
    assert cell.status() == FAILED
    cell.mark_done({"final_return": 1.0})
    assert cell.status() == DONE and not cell.checkpoint_pt.exists() and cell.failure() is None


def test_lock_is_exclusive(tmp_path: Path):
    import multiprocessing as mp

    cell = CellDir(tmp_path / "cell")
    with cell.lock():
        ctx = mp.get_context("spawn")
        with ctx.Pool(1) as pool:
            assert pool.apply(_try_lock, (str(cell.path),)) == "busy"
    assert _try_lock(str(cell.path)) == "locked"


def _try_lock(path: str) -> str:
    from adpo_bench.store.layout import CellBusy, CellDir

    try:
        with CellDir(path).lock():
            return "locked"
    except CellBusy:
        return "busy"
