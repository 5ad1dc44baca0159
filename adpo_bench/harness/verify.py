"""``adpo-bench verify BUNDLE --rerun K``: rerun cells of a bundle here and compare their curves.

A cell is rerun from the config its ``cell.json`` records, in a fresh folder, with the torch thread
count its summary records. Its curve is then

* **reproduced to the bit** when every row of ``curve.jsonl`` but its timings equals the bundle's
  (expected on the same CPU kind, thread count and library versions),
* **within tolerance** when every evaluation of the task's metric is within ``TOLERANCE`` (relative to
  the larger magnitude, at least an absolute 1e-9) of the bundle's,
* else **differs**, naming the first evaluation and quantity that differ. Reinforcement learning
  amplifies float rounding, so on another CPU kind a cell typically differs; that says where, not
  that the bundle is wrong: compare such reruns statistically over seeds.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from adpo_bench import registry
from adpo_bench.fileio import atomic_write_bytes
from adpo_bench.harness.run_cell import run_cell
from adpo_bench.store.bundle import Bundle, cell_records
from adpo_bench.store.layout import CellDir
from adpo_bench.store.merge import untimed

TOLERANCE = 1e-6
REPRODUCED, WITHIN, DIFFERS = "reproduced to the bit", "within tolerance", "differs"


@dataclass(frozen=True)
class RerunResult:
    label: str
    outcome: str
    detail: str


def check_installed(config: dict[str, Any], where: str) -> None:
    """Every registered item the cell names exists here (a one-line RegistryError naming the cell otherwise)."""
    try:
        registry.algorithms.get(config["algorithm"]["name"])
        registry.tasks.get(config["task"]["name"])
        registry.checkpoints.get(config["checkpoint"]["name"])
        for entry in config["optimizers"].values():
            registry.optimizers.get(entry["optimizer"])
    except registry.RegistryError as exc:
        message = exc.args[0] if exc.args else str(exc)
        raise registry.RegistryError(f"cannot rerun {where} here: {message}") from None


def _close(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, int | float) or not isinstance(b, int | float):
        return bool(a == b)
    return abs(a - b) <= max(1e-9, TOLERANCE * max(abs(a), abs(b)))


def compare_curves(recorded: list[dict[str, Any]], rerun: list[dict[str, Any]], metric: str) -> tuple[str, str]:
    recorded, rerun = untimed(recorded), untimed(rerun)
    if recorded == rerun:
        return REPRODUCED, f"{len(rerun)} evaluations equal"
    if len(recorded) != len(rerun):
        return DIFFERS, f"{len(rerun)} evaluations rerun, {len(recorded)} recorded"
    for old, new in zip(recorded, rerun, strict=True):
        for key in (metric, "eval_return_mean", "env_steps"):
            if not _close(old.get(key), new.get(key)):
                here, there = new.get(key), old.get(key)
                return DIFFERS, f"iteration {old.get('iteration')}: {key} {here!r} here, {there!r} recorded"
    return WITHIN, f"every evaluation within {TOLERANCE:g} relative"


def rerun_cells(bundle: Bundle, count: int, workdir: Path, *, seed: int = 0) -> list[RerunResult]:
    """Rerun ``count`` cells drawn at random (``seed``) from the bundle; each in a folder of its own."""
    records = cell_records(bundle)
    chosen = random.Random(seed).sample(records, min(count, len(records)))
    for record in chosen:
        cell = bundle.store.cell_dir(bundle.suite, record["relpath"]).read_cell()["cell"]
        check_installed(cell["config"], record["relpath"])
    results = []
    for record in chosen:
        source = bundle.store.cell_dir(bundle.suite, record["relpath"])
        fresh = CellDir(workdir / record["cell_id"])
        atomic_write_bytes(fresh.cell_json, source.cell_json.read_bytes())
        threads = (source.summary() or {}).get("torch_threads")
        run_cell(fresh, threads=threads if isinstance(threads, int) and threads > 0 else None)
        metric = registry.tasks.get(record["task"]).score_metric
        outcome, detail = compare_curves(source.curve(), fresh.curve(), metric)
        label = f"{record['algorithm']}+{record['arm']} on {record['task']}, seed {record['seed']}"
        results.append(RerunResult(label, outcome, f"{detail} (threads {threads})"))
    return results
