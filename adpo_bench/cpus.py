"""How many torch threads a cell gets: its share of the idle cores this process may use."""

from __future__ import annotations

import os
import time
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
    """The allowed CPUs less those other jobs keep busy, at least 1: threads beyond the idle cores
    oversubscribe them and slow a cell down many times over. Busy is what the CPUs do now (sampled
    from /proc/stat), else the last minute's load average, which still counts a job that has just ended."""
    cores = allowed_cores()
    busy = busy_cores()
    if busy is None:
        try:
            busy = os.getloadavg()[0]
        except OSError:
            return cores
    return max(1, min(cores, round(cores - busy)))


def busy_cores(interval_s: float = 0.25) -> float | None:
    """How many of the CPUs this process may run on are busy over the next ``interval_s`` (the sum of
    their busy fractions in /proc/stat); None where /proc/stat cannot tell."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return None
    before = cpu_times(cpus)
    if before is None:
        return None
    time.sleep(interval_s)
    after = cpu_times(cpus)
    if after is None:
        return None
    busy = 0.0
    for cpu in cpus:
        total = after[cpu][0] - before[cpu][0]
        idle = after[cpu][1] - before[cpu][1]
        busy += (total - idle) / total if total > 0 else 0.0
    return busy


def cpu_times(cpus: list[int]) -> dict[int, tuple[int, int]] | None:
    """(all, idle) clock ticks of each of ``cpus`` since boot, from /proc/stat (idle counts iowait)."""
    try:
        lines = Path("/proc/stat").read_text().splitlines()
    except OSError:
        return None
    times: dict[int, tuple[int, int]] = {}
    for line in lines:
        name, *fields = line.split()
        if name.startswith("cpu") and name[3:].isdigit() and int(name[3:]) in cpus and len(fields) >= 8:
            ticks = [int(x) for x in fields[:8]]  # user nice system idle iowait irq softirq steal
            times[int(name[3:])] = (sum(ticks), ticks[3] + ticks[4])
    return times if set(times) == set(cpus) else None


def threads_per_cell(workers: int, cores: int | None = None) -> int:
    """The torch threads of each of ``workers`` cells running at once: its share of the cores."""
    cores = available_cores() if cores is None else cores
    return max(1, cores // workers)


def rollout_threads(threads: int, env_workers: int) -> int:
    """A cell's torch threads while its envs step in a worker process beside the sampler: that process
    takes one of the cell's cores (oversubscribed OpenMP threads slow a cell down many times over).
    The update, when the envs are idle, has all ``threads``."""
    return max(1, threads - env_workers)
