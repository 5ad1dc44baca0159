"""The default executor: cells in this process (one worker) or in N subprocesses at a time."""

from __future__ import annotations

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor, as_completed

from adpo_bench.cpus import threads_per_cell
from adpo_bench.executors.base import BUSY_EXIT, Job, OnDone, Outcome, run_in_process


class LocalExecutor:
    """``workers == 1``: run cells one after another in this process; else one subprocess per cell.

    ``threads`` None gives each cell its share of the available cores (:func:`threads_per_cell`)."""

    def __init__(self, workers: int = 1, threads: int | None = None) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        self.threads = threads or threads_per_cell(workers)

    def run(self, jobs: list[Job], on_done: OnDone) -> None:
        if self.workers == 1:
            for job in jobs:
                on_done(job, run_in_process(job.path, self.threads))
            return
        with ThreadPoolExecutor(max_workers=self.workers) as pool:
            futures = {pool.submit(self._subprocess, job): job for job in jobs}
            for future in as_completed(futures):
                on_done(futures[future], future.result())

    def _subprocess(self, job: Job) -> Outcome:
        command = [
            sys.executable,
            "-m",
            "adpo_bench",
            "cell",
            "run",
            str(job.path),
            "--threads",
            str(self.threads),
        ]
        with open(job.path / "run.log", "ab") as log:
            result = subprocess.run(command, stdout=log, stderr=subprocess.STDOUT, check=False)
        if result.returncode == 0:
            return Outcome(True)
        if result.returncode == BUSY_EXIT:
            return Outcome(False, f"cell {job.path} is being run by another process", busy=True)
        return Outcome(False, f"exit status {result.returncode}; see {job.path / 'run.log'}")
