"""SLURM (or submitit's local and debug clusters) through submitit: one job per cell, requeued and resumed.

Each cell is submitted as a :class:`ResumableCell`, submitit's checkpointable kind of job (a callable
with a ``checkpoint`` method, as ``submitit.helpers.Checkpointable``): when the job nears its time
limit or is preempted, submitit's signal handler calls ``checkpoint``, which resubmits the same
cell, and requeues the job (on SLURM with ``scontrol requeue``; on the local cluster by restarting
it). The requeued job runs the cell again, which resumes from its last checkpoint (every
``checkpoint_every`` iterations of the suite's ``[execution]``, else every evaluation), so the
finished curve is the uninterrupted one. A job is requeued at most ``max_requeues`` times after
a time limit (submitit's ``max_num_timeout``); preemptions do not count.

Per-cell resources come from the suite's ``[execution]``: ``cpus_per_cell`` (default: ``--threads``,
else 2) and ``gpus_per_cell`` (whole GPUs on SLURM).
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path
from typing import Any

from adpo_bench.executors.base import ExecutorUnavailable, Job, OnDone, Outcome, cell_execution, run_in_process

DEFAULT_CPUS = 2
POLL_S = 1.0


class ResumableCell:
    """One cell as a submitit job: ``__call__`` runs (or resumes) it, ``checkpoint`` resubmits it."""

    def __init__(self, path: str, threads: int | None) -> None:
        self.path, self.threads = path, threads

    def __call__(self) -> Outcome:
        return run_in_process(self.path, self.threads)

    def checkpoint(self, *args: Any, **kwargs: Any) -> Any:
        """Called by submitit before a requeue: the same cell again; its own checkpoints carry the progress."""
        from submitit.helpers import DelayedSubmission

        return DelayedSubmission(ResumableCell(self.path, self.threads))


class SubmititExecutor:
    """Submit each cell as a requeueable submitit job; ``cluster`` is "slurm", "local" or "debug" (in-process)."""

    def __init__(
        self,
        workers: int = 1,
        threads: int | None = None,
        *,
        folder: str | Path = ".submitit",
        cluster: str | None = None,
        max_requeues: int = 3,
        **parameters: Any,
    ) -> None:
        try:
            import submitit
        except ImportError:
            raise ExecutorUnavailable("the slurm executor needs `pip install 'adpo-bench[slurm]'`") from None
        if isinstance(max_requeues, bool) or not isinstance(max_requeues, int) or max_requeues < 0:
            raise ValueError(f"max_requeues must be an int >= 0, got {max_requeues!r}")
        self._executor = submitit.AutoExecutor(
            folder=str(folder),
            cluster=cluster,
            slurm_max_num_timeout=max_requeues,
            local_max_num_timeout=max_requeues,
        )
        self._executor.update_parameters(
            timeout_min=parameters.pop("timeout_min", 24 * 60),
            slurm_array_parallelism=workers,
            **parameters,
        )
        self.threads = threads
        self.cluster = self._executor.cluster

    def _resources(self, job: Job) -> tuple[int, int]:
        execution = cell_execution(job.path)
        cpus = execution.get("cpus_per_cell") or self.threads or DEFAULT_CPUS
        gpus = execution.get("gpus_per_cell") or 0
        if gpus != int(gpus):
            raise ValueError(f"gpus_per_cell = {gpus}: a SLURM job gets whole GPUs (the ray executor shares them)")
        return int(cpus), int(gpus)

    def run(self, jobs: list[Job], on_done: OnDone) -> None:
        groups: dict[tuple[int, int], list[Job]] = defaultdict(list)
        for job in jobs:
            try:
                groups[self._resources(job)].append(job)
            except ValueError as exc:
                on_done(job, Outcome(False, str(exc)))
        pending: list[tuple[Job, Any]] = []
        for (cpus, gpus), group in groups.items():
            self._executor.update_parameters(cpus_per_task=cpus, gpus_per_node=gpus)
            with self._executor.batch():
                handles = [self._executor.submit(ResumableCell(str(job.path), self.threads)) for job in group]
            pending += zip(group, handles, strict=True)
        while pending:
            still = []
            for job, handle in pending:
                if not handle.done():
                    still.append((job, handle))
                    continue
                try:
                    outcome = handle.result()
                except Exception as exc:  # the scheduler's failure (or too many time limits), not the cell's
                    last = (str(exc).strip().splitlines() or [""])[-1]
                    outcome = Outcome(False, f"{type(exc).__name__}: {last}")
                on_done(job, outcome)
            pending = still
            if pending:
                time.sleep(POLL_S)
