"""Ray core tasks, one per cell, for clusters without SLURM.

``address`` joins a running cluster (``"auto"`` for the one ``ray start`` made on this machine,
``"ray://host:10001"`` for a remote head); without it a local instance is started with
``workers × threads`` CPUs and stopped again by :meth:`RayExecutor.close`. Each cell's task asks
for the resources of the suite's ``[execution]``: ``cpus_per_cell`` CPUs (default: its torch
threads) and ``gpus_per_cell`` GPUs, which may be a fraction (0.25: four cells share a GPU).

A task whose worker process dies (killed, out of memory, its node lost) is retried on another
worker up to ``max_retries`` times, and the retry resumes the cell from its last checkpoint; an
exception inside the cell is not retried, it is recorded as the cell's failure. The cell lock
(store/layout.py) keeps a second process, on any executor, from running a cell at the same time:
such a task reports the cell busy instead.
"""

from __future__ import annotations

import os
from typing import Any

from adpo_bench.executors.base import ExecutorUnavailable, Job, OnDone, Outcome, cell_execution, run_in_process


class RayExecutor:
    def __init__(
        self,
        workers: int = 1,
        threads: int | None = None,
        *,
        address: str | None = None,
        max_retries: int = 3,
        num_gpus_per_cell: float = 0.0,
        **init_options: Any,
    ) -> None:
        try:
            import ray
        except ImportError:
            raise ExecutorUnavailable("the ray executor needs `pip install 'adpo-bench[ray]'`") from None
        if isinstance(max_retries, bool) or not isinstance(max_retries, int) or max_retries < 0:
            raise ValueError(f"max_retries must be an int >= 0, got {max_retries!r}")
        self._ray = ray
        self._started = False
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        if not ray.is_initialized():
            options = {"include_dashboard": False, "log_to_driver": False, **init_options}
            if address is None:
                options.setdefault("num_cpus", workers * (threads or 1))
            ray.init(address=address, **options)
            self._started = True
        self.threads = threads or 1
        self.max_retries = max_retries
        self.num_gpus_per_cell = float(num_gpus_per_cell)
        self._remote: Any = ray.remote(run_in_process)

    def resources(self, job: Job) -> dict[str, float]:
        execution = cell_execution(job.path)
        cpus = execution.get("cpus_per_cell") or self.threads
        gpus = execution.get("gpus_per_cell") or self.num_gpus_per_cell
        return {"num_cpus": float(cpus), "num_gpus": float(gpus)}

    def run(self, jobs: list[Job], on_done: OnDone) -> None:
        pending = {}
        for job in jobs:
            task = self._remote.options(**self.resources(job), max_retries=self.max_retries, retry_exceptions=False)
            pending[task.remote(str(job.path), self.threads)] = job
        while pending:
            ready, _ = self._ray.wait(list(pending), num_returns=1)
            for ref in ready:
                job = pending.pop(ref)
                try:
                    outcome = self._ray.get(ref)
                except self._ray.exceptions.RayError as exc:  # its worker died more often than max_retries allows
                    lines = str(exc).strip().splitlines() or [""]
                    outcome = Outcome(False, f"{type(exc).__name__}: {lines[0]}")
                on_done(job, outcome)

    def close(self) -> None:
        """Stop the local Ray instance this executor started (a joined cluster is left running)."""
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False
