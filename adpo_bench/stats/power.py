"""What a verdict table of a given shape can decide: its best case, and its power by simulation.

Power is the chance that a cell with a true effect gets the right verdict, in a table where a share
of the cells (half, at least one) has that effect and the others none. Scores are normal with the
shift that gives the probability of improvement asked for, P(X > Y) = Phi(shift / sqrt 2); the rank
test sees only the order, so any continuous distribution with that PoI under a shift gives the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import norm

from adpo_bench.stats.verdict import CONTROL_TEXT, Control, best_case_level, min_two_sided_p, simulate_labels

POWER_TABLES = (
    400  # simulated tables per estimate: the Monte-Carlo error of a power near 0.8 is about 0.02 / sqrt(cells)
)
MAX_SEEDS = 100
TARGET_POWER = 0.8
TARGET_POI = 0.8
EFFECT_SHARE = 0.5


def poi_shift(poi: float) -> float:
    """The shift of two unit normals whose probability of improvement is ``poi``."""
    if not 0.0 < poi < 1.0:
        raise ValueError(f"poi must lie in (0, 1), got {poi}")
    return float(math.sqrt(2.0) * norm.ppf(poi))


def effect_cells(m: int, share: float = EFFECT_SHARE) -> int:
    return max(1, math.ceil(share * m))


def simulated_power(
    seeds: int,
    m: int,
    poi: float,
    *,
    alpha: float = 0.05,
    control: Control = "fdr",
    share: float = EFFECT_SHARE,
    tables: int = POWER_TABLES,
    seed: int = 0,
) -> float:
    """Share of effect cells decided "above" over ``tables`` simulated tables of m cells, ``seeds`` v ``seeds``."""
    rng = np.random.default_rng(seed)
    k = effect_cells(m, share)
    shift = np.zeros(m)
    shift[:k] = poi_shift(poi)
    x = rng.standard_normal((tables, m, seeds)) + shift[None, :, None]
    y = rng.standard_normal((tables, m, seeds))
    labels = simulate_labels(x, y, alpha=alpha, control=control)
    return float(np.mean(labels[:, :k] == 1))


def seeds_for_power(
    m: int,
    *,
    poi: float = TARGET_POI,
    target: float = TARGET_POWER,
    alpha: float = 0.05,
    control: Control = "fdr",
    share: float = EFFECT_SHARE,
    tables: int = POWER_TABLES,
) -> int | None:
    """The fewest seeds per arm whose simulated power reaches ``target`` (None past MAX_SEEDS).

    Doubling, then bisection, on common random numbers (one seed for every size).
    """

    def enough(n: int) -> bool:
        return simulated_power(n, m, poi, alpha=alpha, control=control, share=share, tables=tables) >= target

    high = 2
    while not enough(high):
        if high >= MAX_SEEDS:
            return None
        high = min(MAX_SEEDS, high * 2)
    low = high // 2 if high > 2 else 1  # enough(low) is False (or low is below any useful size)
    while high - low > 1:
        middle = (low + high) // 2
        if enough(middle):
            high = middle
        else:
            low = middle
    return high


@dataclass(frozen=True)
class TableDesign:
    """What one verdict table of a suite can decide, known before any cell runs."""

    arm: str
    cells: int
    seeds: int
    alpha: float
    control: Control
    min_adjusted_p: float
    seeds_for_80: int | None

    @property
    def decidable(self) -> bool:
        return self.min_adjusted_p <= self.alpha

    def line(self) -> str:
        state = "decidable" if self.decidable else "CANNOT DECIDE ANY CELL"
        needed = f"> {MAX_SEEDS}" if self.seeds_for_80 is None else f"{self.seeds_for_80}"
        return (
            f"{self.arm}: {self.cells} cells, {self.seeds} v {self.seeds} seeds, {CONTROL_TEXT[self.control]} "
            f"at {self.alpha:g}: smallest adjusted p {self.min_adjusted_p:.3g} ({state}); seeds per arm for "
            f"{TARGET_POWER:.0%} power at PoI {TARGET_POI}: {needed}"
        )


def table_design(arm: str, cells: int, seeds: int, *, alpha: float = 0.05, control: Control = "fdr") -> TableDesign:
    """The best case (every cell completely separated) and the seeds needed, for one table."""
    p_min = min_two_sided_p(seeds, seeds) if seeds >= 1 else 1.0
    min_adjusted = min(1.0, p_min * alpha / best_case_level(cells, alpha, control))
    return TableDesign(
        arm=arm,
        cells=cells,
        seeds=seeds,
        alpha=alpha,
        control=control,
        min_adjusted_p=min_adjusted,
        seeds_for_80=seeds_for_power(cells, alpha=alpha, control=control),
    )
