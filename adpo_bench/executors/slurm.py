"""SLURM (or submitit's local/debug clusters) through submitit: one job per cell, resumable on requeue."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from adpo_bench.executors.base import Job, OnDone, Outcome, run_in_process


class SubmititExecutor:
    """Submit each cell as a submitit job; ``cluster`` is "slurm", "local" or "debug" (in-process)."""

    def __init__(
        self,
        workers: int = 1,
        threads: int | None = None,
        *,
        folder: str | Path = ".submitit",
        cluster: str | None = None,
        **parameters: Any,
    ) -> None:
        try:
            import submitit
        except ImportError:
            raise RuntimeError("the slurm executor needs `pip install 'adpo-bench[slurm]'`") from None
        self._executor = submitit.AutoExecutor(folder=str(folder), cluster=cluster)
        self._executor.update_parameters(
            cpus_per_task=threads or 2,
            timeout_min=parameters.pop("timeout_min", 24 * 60),
            slurm_array_parallelism=workers,
            **parameters,
        )
        self.threads = threads

    def run(self, jobs: list[Job], on_done: OnDone) -> None:
        with self._executor.batch():
            submitted = [(job, self._executor.submit(run_in_process, str(job.path), self.threads)) for job in jobs]
        for job, handle in submitted:
            try:
                outcome = handle.result()
            except Exception as exc:  # the scheduler's failure, not the cell's
                outcome = Outcome(False, f"{type(exc).__name__}: {exc}")
            on_done(job, outcome)
