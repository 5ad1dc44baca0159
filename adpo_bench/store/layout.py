"""The result store: plain files the project owns, one folder per cell.

::

    <results>/<suite>/plan.json                      the suite as last planned (every cell id)
    <results>/<suite>/<task>/<algo>/<arm>/seed<k>-<id12>/
        cell.json           resolved config + provenance (written before the cell starts)
        curve.jsonl         one row per evaluation, append-only
        iterations.jsonl    one row per training iteration (timings, losses), append-only
        checkpoint.pt       model, optimizer, RNG and buffer state of a running cell
        summary.json        written last and atomically: the done marker
        failed.json         the error of a failed attempt
        .lock               held (flock) while a process runs the cell

Checkpoints are written before the rows they cover are appended, so the JSONL files never run
ahead of the checkpoint; on resume they are rewritten from it. A kill -9 at any moment leaves
every file either complete or with one torn last line that readers drop.
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from adpo_bench.fileio import atomic_write_bytes, atomic_write_json, read_json, read_jsonl, sync_jsonl

PENDING, RUNNING, PARTIAL, DONE, FAILED = "pending", "running", "partial", "done", "failed"
STATUSES = (PENDING, RUNNING, PARTIAL, DONE, FAILED)


class CellBusy(RuntimeError):
    """Another process holds this cell's lock."""


class CellDir:
    """The files of one cell."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.cell_json = self.path / "cell.json"
        self.curve_jsonl = self.path / "curve.jsonl"
        self.iterations_jsonl = self.path / "iterations.jsonl"
        self.checkpoint_pt = self.path / "checkpoint.pt"
        self.summary_json = self.path / "summary.json"
        self.failed_json = self.path / "failed.json"
        self.lock_file = self.path / ".lock"

    # --- status ----------------------------------------------------------------------------
    def is_locked(self) -> bool:
        if not self.lock_file.exists():
            return False
        with open(self.lock_file, "a+") as fh:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(fh, fcntl.LOCK_UN)
        return False

    def status(self) -> str:
        if self.summary_json.exists():
            return DONE
        if self.is_locked():
            return RUNNING
        if self.failed_json.exists():
            return FAILED
        if self.checkpoint_pt.exists():
            return PARTIAL
        return PENDING

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Exclusive right to run this cell; released by the OS even on kill -9."""
        self.path.mkdir(parents=True, exist_ok=True)
        with open(self.lock_file, "a+") as fh:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise CellBusy(f"cell {self.path} is being run by another process") from None
            fh.seek(0)
            fh.truncate()
            fh.write(f"{socket.gethostname()} pid {os.getpid()} since {time.strftime('%Y-%m-%dT%H:%M:%S')}\n")
            fh.flush()
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    # --- records ---------------------------------------------------------------------------
    def write_cell(self, record: dict[str, Any]) -> None:
        atomic_write_json(self.cell_json, record)

    def read_cell(self) -> dict[str, Any]:
        return read_json(self.cell_json)  # type: ignore[no-any-return]

    def curve(self) -> list[dict[str, Any]]:
        return read_jsonl(self.curve_jsonl)

    def iterations(self) -> list[dict[str, Any]]:
        return read_jsonl(self.iterations_jsonl)

    def summary(self) -> dict[str, Any] | None:
        return read_json(self.summary_json) if self.summary_json.exists() else None

    def failure(self) -> dict[str, Any] | None:
        return read_json(self.failed_json) if self.failed_json.exists() else None

    # --- checkpoints -----------------------------------------------------------------------
    def save_checkpoint(
        self, state: dict[str, Any], curve: list[dict[str, Any]], iterations: list[dict[str, Any]]
    ) -> None:
        """Persist ``state`` with every row so far, then append the rows the files lack."""
        state = {**state, "curve": curve, "iterations": iterations}
        buffer = io.BytesIO()
        torch.save(state, buffer)
        atomic_write_bytes(self.checkpoint_pt, buffer.getvalue())
        sync_jsonl(self.curve_jsonl, curve)
        sync_jsonl(self.iterations_jsonl, iterations)

    def load_checkpoint(self) -> dict[str, Any] | None:
        if not self.checkpoint_pt.exists():
            return None
        state = torch.load(self.checkpoint_pt, map_location="cpu", weights_only=True)
        # The logs may hold a torn line or lack rows appended after the checkpoint: make them match it.
        sync_jsonl(self.curve_jsonl, state["curve"])
        sync_jsonl(self.iterations_jsonl, state["iterations"])
        return state  # type: ignore[no-any-return]

    def reset_logs(self) -> None:
        for path in (self.curve_jsonl, self.iterations_jsonl, self.checkpoint_pt):
            path.unlink(missing_ok=True)

    def mark_done(self, summary: dict[str, Any], keep_checkpoint: bool = False) -> None:
        atomic_write_json(self.summary_json, summary)
        self.failed_json.unlink(missing_ok=True)
        if not keep_checkpoint:
            self.checkpoint_pt.unlink(missing_ok=True)

    def mark_failed(self, error: dict[str, Any]) -> None:
        atomic_write_json(self.failed_json, error)


class ResultStore:
    """All cells of all suites under one results folder."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def suite_dir(self, suite: str) -> Path:
        return self.root / suite

    def cell_dir(self, suite: str, relpath: str) -> CellDir:
        return CellDir(self.suite_dir(suite) / relpath)

    def check_writable(self) -> None:
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            probe = self.root / f".write-probe-{os.getpid()}"
            probe.write_text("ok")
            probe.unlink()
        except OSError as exc:
            raise PermissionError(f"results directory {self.root} is not writable ({exc.strerror})") from None

    def write_plan(self, suite: str, plan: dict[str, Any]) -> None:
        atomic_write_json(self.suite_dir(suite) / "plan.json", plan)

    def read_plan(self, suite: str) -> dict[str, Any] | None:
        path = self.suite_dir(suite) / "plan.json"
        return read_json(path) if path.exists() else None  # type: ignore[no-any-return]

    def suites(self) -> list[str]:
        if not self.root.exists():
            return []
        return sorted(p.name for p in self.root.iterdir() if (p / "plan.json").exists())

    def planned_cells(self, suite: str) -> list[tuple[dict[str, Any], CellDir]]:
        """(cell record, its folder) for every cell of the suite's current plan."""
        plan = self.read_plan(suite)
        if plan is None:
            return []
        return [(rec, self.cell_dir(suite, rec["relpath"])) for rec in plan["cells"]]
