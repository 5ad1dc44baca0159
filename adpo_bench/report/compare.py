"""``adpo-bench compare``: does a rerun on this machine agree with a committed store?

Bit for bit only on the same CPU kind, thread count and library versions (each cell's provenance
records them); elsewhere float rounding grows through training and curves drift apart, so the
rerun is compared statistically:

* each rerun cell's final score against the committed seeds of its (task, algorithm, arm): inside
  their 95 % normal prediction interval, mean ± t(0.975, n - 1) s sqrt(1 + 1/n), which a new seed
  from the same distribution falls in 95 % of the time;
* the verdict of every (arm, task, algorithm) that the rerun has as many seeds of as the store, equal
  in both.

A cell whose curve equals the committed one (timings aside) is reported as reproduced to the bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import t as student_t

from adpo_bench.report.collect import collect
from adpo_bench.report.tables import verdicts
from adpo_bench.store.layout import ResultStore

LEVEL = 0.95


@dataclass(frozen=True)
class CellAgreement:
    label: str
    final: float
    low: float
    high: float
    bitwise: bool

    @property
    def inside(self) -> bool:
        return self.low <= self.final <= self.high


@dataclass(frozen=True)
class Comparison:
    suite: str
    cells: list[CellAgreement]
    verdicts: list[tuple[str, str, str]]  # (cell, rerun's label, committed label) for every verdict cell

    @property
    def verdicts_equal(self) -> bool:
        return all(ours == theirs for _, ours, theirs in self.verdicts)

    def lines(self) -> list[str]:
        inside = sum(c.inside for c in self.cells)
        bitwise = sum(c.bitwise for c in self.cells)
        out = [
            f"{self.suite}: {inside} of {len(self.cells)} rerun cells inside the committed seeds' {LEVEL:.0%} "
            f"prediction interval (a rerun from the same distribution: about {LEVEL:.0%}); {bitwise} reproduced to "
            f"the bit; {len(self.verdicts)} verdicts with the same seed counts "
            f"{'all equal' if self.verdicts_equal else 'DIFFER'}"
        ]
        out += [
            f"  outside: {c.label}: {c.final:.4g} not in [{c.low:.4g}, {c.high:.4g}]"
            for c in self.cells
            if not c.inside
        ]
        out += [
            f"  verdict: {cell}: {ours} here, {theirs} committed"
            for cell, ours, theirs in self.verdicts
            if ours != theirs
        ]
        return out


def prediction_interval(values: list[float], level: float = LEVEL) -> tuple[float, float]:
    """Where one more draw from the values' normal distribution falls with probability ``level``."""
    n = len(values)
    mean = float(np.mean(values))
    if n < 2:
        return mean, mean
    half = float(student_t.ppf(0.5 + level / 2, n - 1)) * float(np.std(values, ddof=1)) * math.sqrt(1 + 1 / n)
    return mean - half, mean + half


def compare_suite(rerun: ResultStore, committed: ResultStore, suite: str) -> Comparison:
    ours, theirs = collect(rerun, suite), collect(committed, suite)
    committed_curves = {c.cell_id: c.values + c.returns for c in theirs.cells}
    cells = []
    for cell in sorted(ours.cells, key=lambda c: (c.task, c.algorithm, c.arm, c.seed)):
        reference = theirs.scores(cell.task, cell.algorithm, cell.arm)
        if not reference:
            continue
        low, high = prediction_interval(reference)
        same = committed_curves.get(cell.cell_id) == cell.values + cell.returns
        label = f"{cell.algorithm}+{cell.arm} on {cell.task}, seed {cell.seed}"
        cells.append(CellAgreement(label, cell.final, low, high, same))
    committed_labels = {(v.arm, v.task, v.algorithm): v for v in verdicts(theirs)}
    pairs: list[tuple[str, str, str]] = []
    for v in verdicts(ours):
        other = committed_labels.get((v.arm, v.task, v.algorithm))
        if v.verdict is None or other is None or other.verdict is None:
            continue
        if (v.verdict.n_candidate, v.verdict.n_baseline) != (other.verdict.n_candidate, other.verdict.n_baseline):
            continue  # a partial rerun: its verdict answers another question
        pairs.append((f"{v.algorithm}+{v.arm} on {v.task}", v.verdict.label, other.verdict.label))
    return Comparison(suite, cells, pairs)
