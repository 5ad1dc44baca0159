"""Ray core tasks, one per cell, for clusters without SLURM."""

from __future__ import annotations

import os
from typing import Any

from adpo_bench.executors.base import Job, OnDone, run_in_process


class RayExecutor:
    def __init__(
        self,
        workers: int = 1,
        threads: int | None = None,
        *,
        address: str | None = None,
        num_gpus_per_cell: float = 0.0,
        **init_options: Any,
    ) -> None:
        try:
            import ray
        except ImportError:
            raise RuntimeError("the ray executor needs `pip install 'adpo-bench[ray]'`") from None
        self._ray = ray
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        if not ray.is_initialized():
            options = {"include_dashboard": False, **init_options}
            if address is None:
                options.setdefault("num_cpus", workers * (threads or 1))
            ray.init(address=address, **options)
        self.threads = threads or 1
        self._remote = ray.remote(num_cpus=self.threads, num_gpus=num_gpus_per_cell)(run_in_process)

    def run(self, jobs: list[Job], on_done: OnDone) -> None:
        pending = {self._remote.remote(str(job.path), self.threads): job for job in jobs}
        while pending:
            ready, _ = self._ray.wait(list(pending), num_returns=1)
            for ref in ready:
                on_done(pending.pop(ref), self._ray.get(ref))
