"""How many torch threads a cell gets: its share of the idle cores this process may use."""

from __future__ import annotations

import os
from pathlib import Path


def allowed_cores() -> int:
    """The CPUs this process may use: its affinity mask, capped by a cgroup (v2) CPU quota."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    try:
        quota, period = Path("/sys/fs/cgroup/cpu.max").read_text().split()
        if quota != "max":
            cores = min(cores, int(quota) // int(period))
    except (OSError, ValueError):
        pass
    return max(1, cores)


def available_cores() -> int:
    """The allowed CPUs less those other jobs keep busy (the last minute's load average), at least 1:
    threads beyond the idle cores oversubscribe them and slow a cell down many times over."""
    cores = allowed_cores()
    try:
        load = os.getloadavg()[0]
    except OSError:
        return cores
    return max(1, min(cores, round(cores - load)))


def threads_per_cell(workers: int, cores: int | None = None) -> int:
    """The torch threads of each of ``workers`` cells running at once: its share of the cores."""
    cores = available_cores() if cores is None else cores
    return max(1, cores // workers)


def rollout_threads(threads: int, env_workers: int) -> int:
    """A cell's torch threads while its envs step in a worker process beside the sampler: that process
    takes one of the cell's cores (oversubscribed OpenMP threads slow a cell down many times over).
    The update, when the envs are idle, has all ``threads``."""
    return max(1, threads - env_workers)
