"""Executor overhead on the smoke suite: cells per hour with 2 local workers against 1, and each executor's
per-cell start cost.

    python benchmarks/executor_overhead.py --output /tmp/overhead       # prints a table, writes overhead.json

* **Throughput**: the smoke suite's first ``--cells`` cells (in plan order: DPPO, both arms, all seeds),
  run by the local executor with 1 worker (in this process) and with 2 (one worker process per cell,
  forked from its fork server, and the same with a fresh interpreter per cell), each into a fresh
  store; cells per hour = cells / wall time.
* **Start cost**: ``--start-cells`` smoke cells cut to one iteration, each run alone by each executor
  (local in-process, local worker processes forked from the fork server and as fresh interpreters,
  submitit's local cluster, a local Ray instance started first);
  a cell's start cost is the executor's wall time for it minus the time the cell itself reports
  (``wall_time_s``: its training and evaluations), i.e. process start, imports, building its envs and
  policy, scheduling and polling. An executor whose extra is missing is skipped.

The machine's load average is recorded before and after: on a shared box other jobs take cores too.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from adpo_bench.executors.base import Job, Outcome
from adpo_bench.executors.local import LocalExecutor
from adpo_bench.harness.driver import run_suite
from adpo_bench.harness.plan import plan
from adpo_bench.harness.run_cell import prepare_cell
from adpo_bench.harness.suite import load_suite, parse_suite
from adpo_bench.store.layout import ResultStore


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def throughput(output: Path, n_cells: int, workers: int, fork_server: bool = True) -> dict[str, Any]:
    suite = load_suite("smoke")
    cells = plan(suite)[:n_cells]
    processes = "in process" if workers == 1 else "fork server" if fork_server else "fresh interpreters"
    store = ResultStore(output / f"throughput-{workers}-{processes.replace(' ', '-')}")
    executor = LocalExecutor(workers=workers, threads=1, fork_server=fork_server)
    start = time.perf_counter()
    report = run_suite(suite, store, cells, cells, executor, progress=False)
    wall = time.perf_counter() - start
    if report.failed:
        raise RuntimeError(f"cells failed: {report.failed}")
    rate = len(cells) / wall * 3600
    return {"workers": workers, "processes": processes, "cells": len(cells), "wall_s": wall, "cells_per_hour": rate}


def _one_iteration_smoke(name: str) -> Any:
    from importlib.resources import files

    raw = tomllib.loads((files("adpo_bench") / "suites" / "smoke.toml").read_text())
    raw["suite"]["name"] = name
    raw["budget"].update(n_iterations=1, eval_every=1)
    return parse_suite(raw, f"smoke cut to one iteration ({name})")


def start_cost(output: Path, label: str, make: Callable[[], Any], n_cells: int) -> dict[str, Any]:
    suite = _one_iteration_smoke(f"start-{label}")
    cells = plan(suite)[:n_cells]
    store = ResultStore(output / f"start-{label}")
    executor = make()
    costs = []
    try:
        for cell in cells:
            cell_dir = store.cell_dir(suite.name, cell.relpath)
            prepare_cell(cell_dir, cell)
            outcomes: list[Outcome] = []
            t0 = time.perf_counter()
            executor.run([Job(cell.label, cell_dir.path)], lambda _job, outcome, sink=outcomes: sink.append(outcome))
            wall = time.perf_counter() - t0
            if outcomes != [Outcome(True)]:
                raise RuntimeError(f"{label}: {cell.label} did not succeed: {outcomes}")
            inside = (cell_dir.summary() or {})["wall_time_s"]
            costs.append({"cell": cell.label, "wall_s": wall, "cell_s": inside, "start_s": wall - inside})
    finally:
        close = getattr(executor, "close", None)
        if callable(close):
            close()
    starts = [c["start_s"] for c in costs]
    return {"executor": label, "cells": costs, "start_s_median": statistics.median(starts), "start_s_max": max(starts)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", type=Path, required=True, help="a folder for the stores and overhead.json")
    parser.add_argument("--cells", type=int, default=10, help="smoke cells for the throughput runs (default 10)")
    parser.add_argument("--start-cells", type=int, default=3, help="one-iteration cells per executor (default 3)")
    parser.add_argument("--skip-throughput", action="store_true")
    parser.add_argument("--skip-start-cost", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    torch.set_num_threads(1)
    args.output.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "host": {"cpus": os.cpu_count(), "machine": platform.machine(), "load_before": _load()},
        "throughput": [],
        "start_cost": [],
    }
    if not args.skip_throughput:
        for workers, fork_server in ((1, True), (2, False), (2, True)):
            result["throughput"].append(throughput(args.output, args.cells, workers, fork_server))
            print(json.dumps(result["throughput"][-1]), flush=True)

    makers: dict[str, Callable[[], Any]] = {
        "local (in-process)": lambda: LocalExecutor(workers=1, threads=1),
        "local (fork server)": lambda: LocalExecutor(workers=2, threads=1),
        "local (fresh interpreter)": lambda: LocalExecutor(workers=2, threads=1, fork_server=False),
    }
    if importlib.util.find_spec("submitit"):
        from adpo_bench.executors.slurm import SubmititExecutor

        makers["slurm (submitit local)"] = lambda: SubmititExecutor(
            workers=1, threads=1, folder=args.output / "submitit", cluster="local"
        )
    if importlib.util.find_spec("ray"):
        from adpo_bench.executors.ray import RayExecutor

        def ray_executor() -> Any:
            t0 = time.perf_counter()
            executor = RayExecutor(workers=1, threads=1)
            result["ray_init_s"] = time.perf_counter() - t0
            return executor

        makers["ray (local instance)"] = ray_executor
    for i, (label, make) in enumerate([] if args.skip_start_cost else makers.items()):
        entry = start_cost(args.output, f"e{i}", make, args.start_cells)
        entry["executor"] = label
        result["start_cost"].append(entry)
        print(json.dumps({k: v for k, v in entry.items() if k != "cells"}), flush=True)
    result["host"]["load_after"] = _load()
    (args.output / "overhead.json").write_text(json.dumps(result, indent=2) + "\n")

    print(f"\nload average before {result['host']['load_before']}, after {result['host']['load_after']}")
    for row in result["throughput"]:
        rate = f"{row['cells_per_hour']:.0f} cells/h"
        print(f"{row['workers']} worker(s), {row['processes']}: {row['cells']} cells in {row['wall_s']:.0f} s = {rate}")
    for entry in result["start_cost"]:
        cost = f"median {entry['start_s_median']:.2f} s, max {entry['start_s_max']:.2f} s"
        print(f"{entry['executor']:<24} start cost per cell: {cost}")
    if "ray_init_s" in result:
        print(f"ray.init of a local instance: {result['ray_init_s']:.1f} s (once per run)")


if __name__ == "__main__":
    main()
