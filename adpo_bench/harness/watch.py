"""Follow running cells through the store: the iteration rows each cell appends as it goes.

Nothing here talks to the processes that run the cells, so any executor whose cells write to a
store this process can read (local subprocesses, Ray on one machine, SLURM on a shared file
system) is followed the same way.
"""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class RowTail:
    """The last complete row of an append-only JSONL file, reading only the bytes added since the
    last look; it starts over when the file is replaced or shrinks (a resume rewrites it)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.last: dict[str, Any] | None = None
        self._offset = 0
        self._inode: int | None = None

    def poll(self) -> dict[str, Any] | None:
        try:
            stat = os.stat(self.path)
        except FileNotFoundError:
            self.last, self._offset, self._inode = None, 0, None
            return None
        if stat.st_ino != self._inode or stat.st_size < self._offset:
            self.last, self._offset, self._inode = None, 0, stat.st_ino
        if stat.st_size > self._offset:
            with open(self.path, "rb") as fh:
                fh.seek(self._offset)
                data = fh.read(stat.st_size - self._offset)
            end = data.rfind(b"\n")
            if end >= 0:  # a line still being written waits for the next look
                self._offset += end + 1
                for line in reversed(data[:end].split(b"\n")):
                    try:
                        self.last = json.loads(line)
                        break
                    except ValueError:
                        continue
        return self.last


@dataclass
class WatchedCell:
    key: str
    iterations_jsonl: Path
    n_iterations: int
    total: int = 0  # iterations this cell will have run when it settles
    done: int = 0
    start: int | None = None  # ``done`` at the first look (a partial cell's earlier iterations)
    settled: bool = False
    tail: RowTail = field(init=False)

    def __post_init__(self) -> None:
        self.total = self.n_iterations
        self.tail = RowTail(self.iterations_jsonl)

    def poll(self) -> None:
        if self.settled:
            return
        row = self.tail.poll()
        iteration = row.get("iteration") if isinstance(row, dict) else None
        self.done = min(iteration, self.n_iterations) if isinstance(iteration, int) else 0
        if self.start is None:
            self.start = self.done

    @property
    def running(self) -> bool:
        return not self.settled and self.start is not None and self.done != self.start


@dataclass(frozen=True)
class Snapshot:
    done: int  # iterations run, over every watched cell
    total: int
    cells_settled: int
    cells_running: int  # moved since the watch began, and not settled
    cells: int


class IterationWatch:
    """Polls the watched cells' iteration rows every ``interval`` seconds in a thread of its own and
    hands each change to ``on_change``; :meth:`settle` records a cell the executor reported."""

    def __init__(
        self, cells: list[WatchedCell], on_change: Callable[[Snapshot], None], *, interval: float = 2.0
    ) -> None:
        self.cells = {cell.key: cell for cell in cells}
        self.on_change = on_change
        self.interval = interval
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last: Snapshot | None = None

    @property
    def started_with(self) -> int:
        """Iterations already on disk at the first look (what a resumed run does not have to redo)."""
        return sum(c.start or 0 for c in self.cells.values())

    def snapshot(self) -> Snapshot:
        cells = list(self.cells.values())
        return Snapshot(
            done=sum(c.done for c in cells),
            total=sum(c.total for c in cells),
            cells_settled=sum(c.settled for c in cells),
            cells_running=sum(c.running for c in cells),
            cells=len(cells),
        )

    def poll(self) -> Snapshot:
        """Look at every unsettled cell once; ``on_change`` hears of it if anything moved."""
        with self._lock:
            for cell in self.cells.values():
                cell.poll()
            return self._publish()

    def settle(self, key: str, completed: bool) -> None:
        """The executor is done with cell ``key``: all its iterations count as run when it completed
        (a diverged cell stops early but leaves nothing to run), else it has nothing more to run."""
        with self._lock:
            cell = self.cells[key]
            cell.poll()
            cell.settled = True
            cell.total = cell.n_iterations if completed else cell.done
            cell.done = cell.total
            self._publish()

    def _publish(self) -> Snapshot:
        snapshot = self.snapshot()
        if snapshot != self._last:
            self._last = snapshot
            self.on_change(snapshot)
        return snapshot

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                self.poll()
            except OSError:  # a file between a rename and its reader: the next look sees it
                continue

    def __enter__(self) -> IterationWatch:
        self.poll()
        self._thread = threading.Thread(target=self._loop, name="adpo-bench-watch", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()


@dataclass(frozen=True)
class LiveIteration:
    """Where a cell is, from its iteration rows: its last iteration, speed and training return."""

    iteration: int
    n_iterations: int | None
    seconds_per_iteration: float  # mean over the last few iterations
    env_steps_per_s: float
    train_return: float | None  # the mean return of the episodes that ended in the last iteration that had one

    def text(self) -> str:
        of = f"/{self.n_iterations}" if self.n_iterations else ""
        parts = [
            f"iteration {self.iteration}{of}",
            f"{self.seconds_per_iteration:.1f} s/it ({self.env_steps_per_s:.0f} env steps/s)",
        ]
        if self.train_return is not None:
            parts.append(f"training return {self.train_return:.1f}")
        if self.n_iterations and self.iteration < self.n_iterations:
            left = (self.n_iterations - self.iteration) * self.seconds_per_iteration
            parts.append(f"~{_duration(left)} of iterations left")
        return ", ".join(parts)


def live_iteration(rows: list[dict[str, Any]], n_iterations: int | None, recent: int = 5) -> LiveIteration | None:
    if not rows:
        return None
    window = rows[-recent:]
    seconds = sum(float(r["rollout_s"]) + float(r["update_s"]) for r in window) / len(window)
    steps = sum(float(r["env_steps_per_s"]) for r in window) / len(window)
    train = next((r["train_return_mean"] for r in reversed(rows) if r.get("train_return_mean") is not None), None)
    return LiveIteration(int(rows[-1]["iteration"]), n_iterations, seconds, steps, train)


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
