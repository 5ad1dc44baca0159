"""Executors run prepared cells; the result store is the only state they share.

A job is a cell folder whose ``cell.json`` is written; running it means ``run_cell`` on that
folder, in this process or as ``python -m adpo_bench cell run FOLDER`` elsewhere. An executor
reports each job's outcome through ``on_done`` as it finishes. A cell whose lock another process
holds is not a failure: its outcome says ``busy`` (``cell run`` exits with :data:`BUSY_EXIT`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol


@dataclass(frozen=True)
class Job:
    label: str
    path: Path


# ``adpo-bench cell run``'s exit status when another process holds the cell (EX_TEMPFAIL)
BUSY_EXIT = 75


class ExecutorUnavailable(RuntimeError):
    """An executor that cannot run here (its optional dependency is missing): a one-line error."""


@dataclass(frozen=True)
class Outcome:
    ok: bool
    error: str | None = None
    busy: bool = False  # another process is running the cell


OnDone = Callable[[Job, Outcome], None]


class Executor(Protocol):
    def run(self, jobs: list[Job], on_done: OnDone) -> None: ...


def cell_execution(path: str | Path) -> dict[str, Any]:
    """The ``[execution]`` settings recorded in a prepared cell's ``cell.json`` ({} where it cannot be read:
    running the cell then reports why)."""
    try:
        record = json.loads((Path(path) / "cell.json").read_text())
        execution = record["cell"]["execution"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    return execution if isinstance(execution, dict) else {}


def run_in_process(path: str | Path, threads: int | None = None) -> Outcome:
    """Run one cell here; any error is recorded in the store by ``run_cell`` and returned."""
    from adpo_bench.harness.run_cell import run_cell
    from adpo_bench.store.layout import CellBusy, CellDir

    try:
        run_cell(CellDir(path), threads=threads)
    except CellBusy as exc:
        return Outcome(False, str(exc), busy=True)
    except Exception as exc:
        return Outcome(False, f"{type(exc).__name__}: {exc}")
    return Outcome(True)
