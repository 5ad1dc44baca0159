"""Executors run prepared cells; the result store is the only state they share.

A job is a cell folder whose ``cell.json`` is written; running it means ``run_cell`` on that
folder, in this process or as ``python -m adpo_bench cell run FOLDER`` elsewhere. An executor
reports each job's outcome through ``on_done`` as it finishes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol


@dataclass(frozen=True)
class Job:
    label: str
    path: Path


@dataclass(frozen=True)
class Outcome:
    ok: bool
    error: str | None = None


OnDone = Callable[[Job, Outcome], None]


class Executor(Protocol):
    def run(self, jobs: list[Job], on_done: OnDone) -> None: ...


def run_in_process(path: str | Path, threads: int | None = None) -> Outcome:
    """Run one cell here; any error is recorded in the store by ``run_cell`` and returned."""
    from adpo_bench.harness.run_cell import run_cell
    from adpo_bench.store.layout import CellBusy, CellDir

    try:
        run_cell(CellDir(path), threads=threads)
    except CellBusy as exc:
        return Outcome(False, str(exc))
    except Exception as exc:
        return Outcome(False, f"{type(exc).__name__}: {exc}")
    return Outcome(True)
