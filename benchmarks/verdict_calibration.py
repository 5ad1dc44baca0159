"""The verdict rule's measured error rate and power, as the tables the README shows.

    python benchmarks/verdict_calibration.py --output /tmp/verdicts.md             # 20,000 tables per figure
    python benchmarks/verdict_calibration.py --output /tmp/verdicts.md --tables 2000

* Calibration: null tables (both arms of every cell from one distribution) of several shapes and
  sizes; the share of tables with any *above* or *below*, against the stated alpha = 0.05.
* Power: the share of effect cells decided *above*, when half a table's cells have a true effect of
  probability of improvement 0.7, 0.8 or 0.9 (normal scores shifted), for 3, 5, 10 and 20 seeds per
  arm and the table sizes of the built-in suites.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from adpo_bench.harness.suite import builtin_suites, load_suite
from adpo_bench.report.design import table_designs
from adpo_bench.stats import simulated_power
from adpo_bench.stats.verdict import CONTROL_TEXT, Control, simulate_labels

ALPHA = 0.05
SEEDS = (3, 5, 10, 20)
POIS = (0.7, 0.8, 0.9)
NULL_SIZES = ((1, 5), (6, 5), (6, 10), (36, 5), (36, 10))


def null_draws(rng: np.random.Generator, shape: str, size: tuple[int, ...]) -> np.ndarray:
    if shape == "normal":
        return rng.standard_normal(size)
    if shape == "skewed (lognormal, sigma 1.5)":
        return rng.lognormal(0.0, 1.5, size)
    if shape == "heavy ties (4 values)":
        return rng.integers(0, 4, size).astype(float)
    scores = rng.normal(0.5, 0.1, size)  # 30 % of runs at a diverged floor
    return np.where(rng.random(size) < 0.3, 0.0, scores)


SHAPES = ("normal", "skewed (lognormal, sigma 1.5)", "heavy ties (4 values)", "30 % at a diverged floor")


def null_rate(shape: str, cells: int, seeds: int, control: Control, tables: int) -> float:
    rng = np.random.default_rng(hash_seed(shape, cells, seeds, control))
    x = null_draws(rng, shape, (tables, cells, seeds))
    y = null_draws(rng, shape, (tables, cells, seeds))
    return float(np.mean((simulate_labels(x, y, alpha=ALPHA, control=control) != 0).any(axis=1)))


def hash_seed(*parts: object) -> int:
    return sum((i + 1) * ord(c) for i, c in enumerate(repr(parts))) % 2**32


def calibration_table(tables: int) -> list[str]:
    error = 3 * np.sqrt(ALPHA * (1 - ALPHA) / tables)
    lines = [
        f"Tables with any verdict when nothing differs ({tables:,} null tables per figure; alpha = {ALPHA}, "
        f"three Monte-Carlo standard errors = {error:.4f}):",
        "",
        "| shape | control | " + " | ".join(f"{c} cells, {n} v {n}" for c, n in NULL_SIZES) + " |",
        "|---|---|" + "---|" * len(NULL_SIZES),
    ]
    for shape in SHAPES:
        for control in ("fdr", "fwer"):
            rates = [null_rate(shape, c, n, control, tables) for c, n in NULL_SIZES]  # type: ignore[arg-type]
            lines.append(f"| {shape} | {control} | " + " | ".join(f"{r:.4f}" for r in rates) + " |")
    return lines


def suite_table_sizes() -> list[tuple[int, Control]]:
    sizes = {(d.cells, d.control) for name in builtin_suites() for d in table_designs(load_suite(name))}
    return sorted(sizes)


def power_table(tables: int) -> list[str]:
    lines = [
        f"Power: the share of effect cells decided *above* when half a table's cells have the effect ({tables:,} "
        f"tables per figure), by cells per table (the built-in suites' sizes) and seeds per arm:",
        "",
        "| cells | control | PoI | " + " | ".join(f"{n} v {n}" for n in SEEDS) + " |",
        "|---|---|---|" + "---|" * len(SEEDS),
    ]
    for cells, control in suite_table_sizes():
        for poi in POIS:
            power = [simulated_power(n, cells, poi, control=control, tables=tables) for n in SEEDS]
            lines.append(f"| {cells} | {control} | {poi} | " + " | ".join(f"{p:.2f}" for p in power) + " |")
    return lines


def report(tables: int) -> str:
    controls = "; ".join(f"{k}: {v}" for k, v in CONTROL_TEXT.items())
    parts = [
        "# The verdict rule's error rate and power, by simulation",
        "",
        f"Made by `python benchmarks/verdict_calibration.py --output docs/verdict-calibration.md --tables {tables}`; "
        'the rule and its reasoning: the README\'s "How a verdict is decided". Controls: ' + controls + ".",
        "",
        *calibration_table(tables),
        "",
        *power_table(tables // 10 or 1),
        "",
    ]
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--output", type=Path, required=True, help="Markdown file to write")
    parser.add_argument(
        "--tables", type=int, default=20_000, help="null tables per calibration figure (power: a tenth)"
    )
    args = parser.parse_args(argv)
    text = report(args.tables)
    args.output.write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
