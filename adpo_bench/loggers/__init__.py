"""Loggers: a cell's numbers sent to the tools researchers watch training in, as the cell runs.

A logger is registered in the ``adpo_bench.loggers`` entry-point group as a callable
``(run: LoggerRun) -> Logger``; the built-ins are ``tensorboard`` and ``wandb`` (optional extras).
A run chooses them with ``adpo-bench run --logger NAME`` (or a suite's ``[execution] loggers``);
they are no part of a cell's identity. The harness sends every iteration row (``train/<key>``) and
every evaluation (``eval/<key>``) at its iteration; a resumed cell starts its loggers at the
iteration after its checkpoint, so that no step is logged twice. A logger that fails never fails
the cell: it is reported once and dropped.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

LOGGERS_ENV = "ADPO_BENCH_LOGGERS"  # comma-separated logger names, set by `adpo-bench run --logger`
FOLDER = "loggers"  # inside a cell's folder: each logger's files in a folder of its own


@dataclass(frozen=True)
class LoggerRun:
    """What a logger is told about the cell it logs."""

    name: str  # e.g. "demo/hopper/dppo/adapg/seed0"
    cell_id: str
    config: dict[str, Any]
    folder: Path  # where the logger may write (created for it)
    start_step: int  # the first iteration this run of the cell logs (0 fresh, checkpoint + 1 resumed)


class Logger(Protocol):
    def log(self, prefix: str, row: dict[str, Any], step: int) -> None: ...

    def close(self) -> None: ...


def scalars(row: dict[str, Any]) -> dict[str, float]:
    """The numbers of a row (booleans and missing values left out)."""
    return {k: float(v) for k, v in row.items() if isinstance(v, int | float) and not isinstance(v, bool)}


def chosen_loggers(execution: dict[str, Any]) -> list[str]:
    """The suite's ``[execution] loggers`` and those the command line asked for, each once."""
    named = list(execution.get("loggers") or [])
    named += [n for n in os.environ.get(LOGGERS_ENV, "").split(",") if n]
    return list(dict.fromkeys(named))


class Loggers:
    """Every chosen logger, each dropped (and reported once) at its first failure."""

    def __init__(self, names: Iterable[str], run: LoggerRun) -> None:
        from adpo_bench import registry

        self._run = run
        self._open: dict[str, Logger] = {}
        for name in names:
            self._guard(name, lambda name=name: self._start(name, registry.loggers.get(name)))

    def _start(self, name: str, factory: Any) -> None:
        self._open[name] = factory(_with(self._run, self._run.folder / FOLDER / name))

    def _guard(self, name: str, action: Any) -> None:
        try:
            action()
        except Exception as exc:
            self._open.pop(name, None)
            print(
                f"adpo-bench: {self._run.name}: logger {name!r} failed ({type(exc).__name__}: {exc}); the cell goes "
                "on without it",
                file=sys.stderr,
                flush=True,
            )

    def log(self, prefix: str, row: dict[str, Any]) -> None:
        step = int(row["iteration"])
        for name, logger in list(self._open.items()):
            self._guard(name, lambda logger=logger: logger.log(prefix, scalars(row), step))

    def close(self) -> None:
        for name, logger in list(self._open.items()):
            self._guard(name, logger.close)
        self._open.clear()


def _with(run: LoggerRun, folder: Path) -> LoggerRun:
    folder.mkdir(parents=True, exist_ok=True)
    return LoggerRun(run.name, run.cell_id, run.config, folder, run.start_step)
