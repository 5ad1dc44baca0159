"""The default executor: cells in this process (one worker) or in N worker processes at a time.

With several workers each cell runs in a process of its own, as ``adpo-bench cell run FOLDER``
would, its output appended to the cell's run.log. Where the platform has the ``forkserver`` start
method the processes fork from a server that imported torch and the harness once, so a cell starts
in milliseconds instead of the seconds a fresh interpreter takes to import them; elsewhere each
cell is a fresh ``python -m adpo_bench cell run``.
"""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor, as_completed
from multiprocessing.context import BaseContext
from pathlib import Path

from adpo_bench.cpus import threads_per_cell
from adpo_bench.executors.base import BUSY_EXIT, Job, OnDone, Outcome, run_in_process

# what a cell imports before its first step, the fork server once: the harness, torch._dynamo (which
# torch.optim imports when the first optimizer is built: over a second), the built-in algorithms and
# optimizers, and the tasks that need no optional extra (a module that fails to import is skipped)
WORKER_PRELOAD = [
    "torch._dynamo",
    "adpo_bench.cli",
    "adpo_bench.harness.run_cell",
    *(f"adpo_bench.algorithms.{name}" for name in ("dppo", "dipo", "idql", "dawr", "qsm", "dql")),
    "adpo_bench.optimizers.adamw",
    "adpo_bench.optimizers.adapg",
    "adpo_bench.checkpoints.builtin",
    "adpo_bench.tasks.reach",
    "adpo_bench.tasks.mujoco",
    "gymnasium.envs.mujoco",
]


def worker_context() -> BaseContext | None:
    """The fork server's multiprocessing context, None where the platform has none."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return None
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(WORKER_PRELOAD)  # no effect once this process's server runs
    return context


def cell_run_arguments(path: str, threads: int) -> list[str]:
    """``adpo-bench``'s arguments that run one prepared cell, in whichever process runs it."""
    return ["cell", "run", path, "--threads", str(threads)]


def run_forked_cell(path: str, threads: int, environ: dict[str, str]) -> None:
    """A worker process's body: ``adpo-bench cell run`` on ``path``, in the starting process's
    environment (the server's is from when it started), stdout and stderr appended to run.log."""
    os.environ.clear()
    os.environ.update(environ)
    from adpo_bench import registry
    from adpo_bench.cli import main

    for plugins in registry.ALL.values():
        plugins.refresh()  # entry points installed since the server started
    log = os.open(Path(path) / "run.log", os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    sys.stdout.flush()
    sys.stderr.flush()
    os.dup2(log, 1)
    os.dup2(log, 2)
    os.close(log)
    sys.exit(main(cell_run_arguments(path, threads)))


class LocalExecutor:
    """``workers == 1``: run cells one after another in this process; else one worker process per cell,
    forked from the fork server unless ``fork_server`` is False (or the platform has none).

    ``threads`` None gives each cell its share of the available cores (:func:`threads_per_cell`)."""

    def __init__(self, workers: int = 1, threads: int | None = None, fork_server: bool = True) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        self.threads = threads or threads_per_cell(workers)
        self.context = worker_context() if workers > 1 and fork_server else None

    def run(self, jobs: list[Job], on_done: OnDone) -> None:
        if self.workers == 1:
            for job in jobs:
                on_done(job, run_in_process(job.path, self.threads))
            return
        with ThreadPoolExecutor(max_workers=self.workers) as pool:
            futures = {pool.submit(self.run_job, job): job for job in jobs}
            try:
                for future in as_completed(futures):
                    on_done(futures[future], future.result())
            except BaseException:  # Ctrl-C: the running cells see it too; the queued ones must not start
                for future in futures:
                    future.cancel()
                raise

    def run_job(self, job: Job) -> Outcome:
        """One cell in a worker process of its own; its outcome from the process's exit status."""
        path = str(Path(job.path).resolve())
        if self.context is None:
            command = [sys.executable, "-m", "adpo_bench", *cell_run_arguments(path, self.threads)]
            with open(Path(path) / "run.log", "ab") as log:
                status = subprocess.run(command, stdout=log, stderr=subprocess.STDOUT, check=False).returncode
        else:
            process = self.context.Process(  # type: ignore[attr-defined]
                target=run_forked_cell, args=(path, self.threads, dict(os.environ)), name=f"cell {job.label}"
            )
            process.start()
            process.join()
            status = process.exitcode
        if status == 0:
            return Outcome(True)
        if status == BUSY_EXIT:
            return Outcome(False, f"cell {job.path} is being run by another process", busy=True)
        ended = f"killed by signal {-status}" if status is not None and status < 0 else f"exit status {status}"
        return Outcome(False, f"{ended}; see {job.path / 'run.log'}")
