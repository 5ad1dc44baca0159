"""The result store: plain files the project owns, one folder per cell.

::

    <results>/<suite>/plan.json                      the suite as last planned (every cell id)
    <results>/<suite>/<task>/<algo>/<arm>/seed<k>-<id12>/
        cell.json           resolved config + provenance (written before the cell starts)
        curve.jsonl         one row per evaluation, append-only, written with the checkpoint that covers it
        iterations.jsonl    one row per training iteration (timings, losses), appended as each one ends
        checkpoint.pt       model, optimizer, RNG and buffer state of a running cell, sealed by its sha256
        checkpoint.pt.prev  the checkpoint before it, kept for when the newest is torn or corrupt
        summary.json        written last and atomically: the done marker
        diverged.json       where a diverged cell stopped (written just before its summary)
        failed.json         the error of a failed attempt
        .lock               held (flock) while a process runs the cell
    <results>/leaderboards/<suite>/                  the store's leaderboards (report/leaderboard.py)

Checkpoints are written before the curve rows they cover are appended, so curve.jsonl never runs
ahead of the checkpoint. Iteration rows are appended as each iteration ends, so that a running
cell can be watched (``adpo-bench status -v``, the progress of ``adpo-bench run``); they may run
ahead of the checkpoint by the iterations since it. On resume both files are made to hold exactly
the checkpoint's rows (the rows past it are dropped and written again as the cell reruns those
iterations). A kill -9 at any moment leaves every file either complete or with one torn last line
that readers drop. Every path built from a
name (a suite's, or a relpath read back from plan.json) is checked to lie inside the store.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import json
import os
import re
import socket
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import torch

from adpo_bench.fileio import (
    CorruptFile,
    append_jsonl,
    atomic_write_bytes,
    atomic_write_json,
    pid_alive,
    read_jsonl,
    read_record,
    sync_jsonl,
)
from adpo_bench.names import LEADERBOARDS_DIR, InvalidName, PathEscape, check_name, inside, is_valid_name

PENDING, RUNNING, PARTIAL, DONE, DIVERGED, FAILED = "pending", "running", "partial", "done", "diverged", "failed"
STATUSES = (PENDING, RUNNING, PARTIAL, DONE, DIVERGED, FAILED)
FINISHED = (DONE, DIVERGED)
RECORD_FILES = ("cell.json", "curve.jsonl", "iterations.jsonl", "summary.json", "diverged.json")  # a result's own
CURVE_TIMINGS = ("wall_time", "env_steps_per_s")  # the fields of a curve row that depend on the machine, not the run
# A resume checkpoint is torch.save's bytes followed by this tag and their sha256 in hex.
SEAL_TAG = b"\n#adpo-bench checkpoint sha256 "
SEAL_LENGTH = len(SEAL_TAG) + 64 + 1
# the line a cell's lock holder writes into .lock (CellDir.lock)
HOLDER = re.compile(r"(?P<host>\S+) pid (?P<pid>[1-9][0-9]{0,8}) since \S+\n")
PLAN_KEYS: dict[str, type] = {
    "suite": str,
    "baseline": str,
    "arms": list,
    "tasks": list,
    "algorithms": list,
    "metrics": dict,
}
PLAN_CELL_KEYS: dict[str, type] = {
    "cell_id": str,
    "relpath": str,
    "algorithm": str,
    "arm": str,
    "task": str,
    "seed": int,
}


class CorruptCheckpoint(ValueError):
    """A resume checkpoint that is torn or whose bytes do not match its recorded sha256."""


def seal(payload: bytes) -> bytes:
    return payload + SEAL_TAG + hashlib.sha256(payload).hexdigest().encode() + b"\n"


def unseal(data: bytes) -> bytes | None:
    """The payload of a sealed checkpoint, None when ``data`` ends in no seal (torn, or unsealed);
    :class:`CorruptCheckpoint` when the seal does not match the bytes."""
    trailer = data[-SEAL_LENGTH:]
    if len(data) < SEAL_LENGTH or not trailer.startswith(SEAL_TAG) or not trailer.endswith(b"\n"):
        return None
    payload = data[:-SEAL_LENGTH]
    if hashlib.sha256(payload).hexdigest().encode() != trailer[len(SEAL_TAG) : -1]:
        raise CorruptCheckpoint("its bytes do not match its recorded sha256")
    return payload


def _say(message: str) -> None:
    print(f"adpo-bench: {message}", file=sys.stderr, flush=True)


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
        self.previous_pt = self.path / "checkpoint.pt.prev"
        self.summary_json = self.path / "summary.json"
        self.diverged_json = self.path / "diverged.json"
        self.failed_json = self.path / "failed.json"
        self.lock_file = self.path / ".lock"

    # --- status ----------------------------------------------------------------------------
    def is_locked(self) -> bool:
        """Whether a process holds this cell's lock, tested without taking it.

        Trying the flock, even without blocking and for an instant, holds it for that instant: a process
        starting the cell then fails to lock it and skips it as running elsewhere. So the holder's own line
        is read instead (:meth:`lock` writes ``<host> pid <pid> since <time>`` once it holds the lock and
        empties the file before it lets go): an empty file, or one naming a process of this host that is
        gone (killed before it could empty it), means free. A holder on another host (a shared filesystem)
        cannot be looked up from here, nor can a line caught half-written: only for those is the flock
        tried. The probe only informs: whoever then runs the cell still has to take the lock.
        """
        try:
            text = self.lock_file.read_text(encoding="utf-8", errors="replace")
        except FileNotFoundError:
            return False
        except OSError as exc:
            raise self._unusable_lock(exc) from None
        if not text:
            return False
        holder = HOLDER.fullmatch(text)
        if holder is not None and holder["host"] == socket.gethostname():
            return pid_alive(int(holder["pid"]))
        return self._flock_held()

    def _flock_held(self) -> bool:
        with open(self.lock_file, "a+") as fh:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(fh, fcntl.LOCK_UN)
        return False

    def _unusable_lock(self, exc: OSError) -> CorruptFile:
        return CorruptFile(
            f"{self.lock_file} cannot serve as the cell's lock file ({exc.strerror}); remove it "
            "(`adpo-bench run` recreates it), nothing in the cell was changed"
        )

    def status(self) -> str:
        if self.summary_json.exists():
            return DIVERGED if self.diverged_json.exists() else DONE
        if self.is_locked():
            return RUNNING
        if self.failed_json.exists():
            return FAILED
        if self.checkpoint_pt.exists() or self.previous_pt.exists():
            return PARTIAL
        return PENDING

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Exclusive right to run this cell; released by the OS even on kill -9.

        :class:`CellBusy` when another process holds it, :class:`CorruptFile` when ``.lock`` cannot be
        opened as a file (a folder of that name, say)."""
        self.path.mkdir(parents=True, exist_ok=True)
        try:
            fh = open(self.lock_file, "a+", encoding="utf-8")
        except OSError as exc:
            raise self._unusable_lock(exc) from None
        with fh:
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
                fh.truncate(0)  # is_locked reads an empty file as free
                fh.flush()
                fcntl.flock(fh, fcntl.LOCK_UN)

    # --- records ---------------------------------------------------------------------------
    def write_cell(self, record: dict[str, Any]) -> None:
        atomic_write_json(self.cell_json, record)

    def read_cell(self) -> dict[str, Any]:
        return read_record(self.cell_json, f"restore it, or delete the folder {self.path} to run the cell afresh")

    def curve(self) -> list[dict[str, Any]]:
        """The cell's evaluations. A running cell's last row may be torn by a kill and is dropped; a finished
        cell's curve must be whole: :class:`CorruptFile`, naming the cell, when it is missing, holds a row
        that is not JSON, or holds fewer or more rows than its summary counts."""
        if not self.summary_json.exists():
            return read_jsonl(self.curve_jsonl)
        remedy = f"restore it from a copy, or delete the folder {self.path} to run the cell afresh"
        where = f"cell {self.path} is finished but its curve.jsonl"
        try:
            text = self.curve_jsonl.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise CorruptFile(f"{where} is missing; {remedy}") from None
        except UnicodeDecodeError:
            raise CorruptFile(f"{where} is not UTF-8 text; {remedy}") from None
        rows = []
        for number, line in enumerate(text.splitlines(), start=1):
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                row = None
            if not isinstance(row, dict):
                raise CorruptFile(f"{where} has a torn or garbage row at line {number}; {remedy}")
            rows.append(row)
        if not text.endswith("\n"):
            raise CorruptFile(f"{where} is torn (its last row has no line end); {remedy}")
        expected = (self.summary() or {}).get("n_evaluations")
        if isinstance(expected, int) and expected != len(rows):
            raise CorruptFile(f"{where} holds {len(rows)} evaluations, its summary {expected}; {remedy}")
        return rows

    def iterations(self) -> list[dict[str, Any]]:
        return read_jsonl(self.iterations_jsonl)

    def summary(self) -> dict[str, Any] | None:
        if not self.summary_json.exists():
            return None
        return read_record(self.summary_json, "delete it, then `adpo-bench run` runs the cell again")

    def divergence(self) -> dict[str, Any] | None:
        if not self.diverged_json.exists():
            return None
        return read_record(self.diverged_json, "delete it and summary.json, then `adpo-bench run` runs the cell again")

    def failure(self) -> dict[str, Any] | None:
        if not self.failed_json.exists():
            return None
        return read_record(self.failed_json, "delete it; the cell then resumes from its checkpoint")

    # --- checkpoints -----------------------------------------------------------------------
    def save_checkpoint(
        self, state: dict[str, Any], curve: list[dict[str, Any]], iterations: list[dict[str, Any]]
    ) -> None:
        """Persist ``state`` with every row so far (the last checkpoint kept as the previous one),
        then append the rows the files lack."""
        state = {**state, "curve": curve, "iterations": iterations}
        buffer = io.BytesIO()
        torch.save(state, buffer)
        if self.checkpoint_pt.exists():
            os.replace(self.checkpoint_pt, self.previous_pt)
        atomic_write_bytes(self.checkpoint_pt, seal(buffer.getvalue()))
        sync_jsonl(self.curve_jsonl, curve)
        sync_jsonl(self.iterations_jsonl, iterations)

    def append_iteration(self, row: dict[str, Any]) -> None:
        """Append one finished iteration's row; the next checkpoint covers it (``sync_jsonl`` finds it there)."""
        append_jsonl(self.iterations_jsonl, [row])

    def _read_checkpoint(self, path: Path) -> dict[str, Any]:
        data = path.read_bytes()
        payload = unseal(data)
        try:
            # unsealed: torn by a kill, or written before checkpoints were sealed (then it loads whole)
            state = torch.load(io.BytesIO(data if payload is None else payload), map_location="cpu", weights_only=True)
        except Exception as exc:
            reason = "no checksum at its end: torn or truncated" if payload is None else "unreadable"
            raise CorruptCheckpoint(f"{reason}; torch.load fails with {type(exc).__name__}") from None
        if not isinstance(state, dict) or not {"curve", "iterations"} <= set(state):
            raise CorruptCheckpoint("not a cell checkpoint")
        return state

    def load_checkpoint(self, say: Callable[[str], None] = _say) -> dict[str, Any] | None:
        """The newest good checkpoint; a torn or corrupt one is removed and the previous one used.

        ``say`` gets one line for each checkpoint that had to be set aside."""
        for path in (self.checkpoint_pt, self.previous_pt):
            if not path.exists():
                continue
            try:
                state = self._read_checkpoint(path)
            except CorruptCheckpoint as exc:
                path.unlink()
                fallback = (
                    "resuming from checkpoint.pt.prev"
                    if path == self.checkpoint_pt and self.previous_pt.exists()
                    else "restarting the cell from its first iteration"
                )
                say(f"{path} is corrupt ({exc}); removed it, {fallback}")
                continue
            # The logs may hold a torn line, lack rows the checkpoint has, or hold iteration rows past it: match it.
            sync_jsonl(self.curve_jsonl, state["curve"])
            sync_jsonl(self.iterations_jsonl, state["iterations"])
            return state
        return None

    def reset_logs(self) -> None:
        for path in (self.curve_jsonl, self.iterations_jsonl, self.checkpoint_pt, self.previous_pt):
            path.unlink(missing_ok=True)

    def clear_outcome(self) -> bool:
        """Forget a finished cell's outcome and logs, so that it runs again from scratch: only while holding
        the cell's lock, so that nothing a process running the cell wrote is deleted. False, with nothing
        cleared, when another process holds it (that process runs the cell); :class:`CorruptFile` when the
        lock cannot be taken at all."""
        try:
            with self.lock():
                for path in (self.summary_json, self.diverged_json, self.failed_json):
                    path.unlink(missing_ok=True)
                self.reset_logs()
        except CellBusy:
            return False
        return True

    def mark_done(self, summary: dict[str, Any], keep_checkpoint: bool = False) -> None:
        atomic_write_json(self.summary_json, summary)
        self.failed_json.unlink(missing_ok=True)
        if not keep_checkpoint:
            self.checkpoint_pt.unlink(missing_ok=True)
            self.previous_pt.unlink(missing_ok=True)

    def mark_diverged(self, divergence: dict[str, Any], summary: dict[str, Any]) -> None:
        """A finished outcome: where training stopped, then the summary (the done marker)."""
        atomic_write_json(self.diverged_json, divergence)
        self.mark_done(summary)

    def mark_failed(self, error: dict[str, Any]) -> None:
        atomic_write_json(self.failed_json, error)


class ResultStore:
    """All cells of all suites under one results folder."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def suite_dir(self, suite: str) -> Path:
        check_name(suite, "suite name", f"result store {self.root}")
        if suite == LEADERBOARDS_DIR:
            raise InvalidName(f"result store {self.root}: the name {suite!r} is kept for the store's leaderboards")
        return inside(self.root, suite)

    def plan_json(self, suite: str) -> Path:
        return self.suite_dir(suite) / "plan.json"

    def cell_dir(self, suite: str, relpath: str) -> CellDir:
        return CellDir(inside(self.suite_dir(suite), relpath))

    def leaderboards(self) -> Path:
        """Where this store's leaderboards go unless the user names another folder."""
        return self.root / LEADERBOARDS_DIR

    def check_writable(self) -> None:
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            probe = self.root / f".write-probe-{os.getpid()}"
            probe.write_text("ok")
            probe.unlink()
        except OSError as exc:
            raise PermissionError(f"results directory {self.root} is not writable ({exc.strerror})") from None

    def write_plan(self, suite: str, plan: dict[str, Any]) -> None:
        atomic_write_json(self.plan_json(suite), plan)

    def read_plan(self, suite: str) -> dict[str, Any] | None:
        """The suite's plan, checked: every name valid and every cell folder inside the store."""
        path = self.plan_json(suite)
        if not path.exists():
            return None
        remedy = f"`adpo-bench run --suite {suite} …` rewrites it, or restore it from a copy"
        plan = read_record(path, remedy)
        try:
            _check_plan(plan)
            for record in plan["cells"]:
                self.cell_dir(suite, record["relpath"])
        except (InvalidName, PathEscape, TypeError, KeyError) as exc:
            reason = f"lacks {exc}" if isinstance(exc, KeyError) else str(exc)
            raise CorruptFile(f"{path} is corrupt ({reason}); {remedy}") from None
        return plan

    def suites(self) -> list[str]:
        if not self.root.exists():
            return []
        return sorted(
            p.name
            for p in self.root.iterdir()
            if is_valid_name(p.name) and p.name != LEADERBOARDS_DIR and (p / "plan.json").exists()
        )

    def planned_cells(self, suite: str) -> list[tuple[dict[str, Any], CellDir]]:
        """(cell record, its folder) for every cell of the suite's current plan."""
        plan = self.read_plan(suite)
        if plan is None:
            return []
        return [(rec, self.cell_dir(suite, rec["relpath"])) for rec in plan["cells"]]


def _check_plan(plan: dict[str, Any]) -> None:
    where = "plan"
    for key, kind in PLAN_KEYS.items():
        if not isinstance(plan[key], kind):
            raise TypeError(f"{key!r} is not a {kind.__name__}")
    for name in (plan["suite"], plan["baseline"]):
        check_name(name, "name", where)
    for key in ("arms", "tasks", "algorithms"):
        for name in plan[key]:
            check_name(name, key[:-1], where)
    if not isinstance(plan["cells"], list):
        raise TypeError("'cells' is not a list")
    for i, record in enumerate(plan["cells"]):
        if not isinstance(record, dict):
            raise TypeError(f"cells[{i}] is not an object")
        for key, kind in PLAN_CELL_KEYS.items():
            if not isinstance(record[key], kind):
                raise TypeError(f"cells[{i}].{key} is not a {kind.__name__}")
        for key in ("algorithm", "arm", "task"):
            check_name(record[key], key, f"cells[{i}]")
            if record[key] not in plan[f"{key}s"]:
                raise TypeError(f"cells[{i}].{key} {record[key]!r} is not among the plan's {key}s")
    missing = [t for t in plan["tasks"] if not isinstance(plan["metrics"].get(t), str)]
    if missing:
        raise TypeError(f"'metrics' names no metric for {missing}")
