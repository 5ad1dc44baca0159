"""The verdict table's error rate, measured by simulation against the level it states.

Null tables draw both arms of every cell from one distribution; a table "errs" when any cell gets
*above* or *below*. Each rate must lie at or below alpha within three Monte-Carlo standard errors.
"""

import zlib
from collections.abc import Callable

import numpy as np
import pytest

from adpo_bench.stats import verdict_table
from adpo_bench.stats.verdict import simulate_labels

ALPHA = 0.05
Draw = Callable[[np.random.Generator, tuple[int, ...]], np.ndarray]


def normal(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return rng.standard_normal(shape)


def skewed(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return rng.lognormal(0.0, 1.5, shape)


def heavy_ties(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return rng.integers(0, 4, shape).astype(float)  # like success rates of a few episodes


def diverged_floor(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    scores = rng.normal(0.5, 0.1, shape)
    return np.where(rng.random(shape) < 0.3, 0.0, scores)  # 30 % of runs collapse to the floor


SHAPES = {"normal": normal, "skewed": skewed, "heavy ties": heavy_ties, "diverged floor": diverged_floor}
TABLES = [(1, 5, 5), (6, 5, 5), (6, 10, 10), (36, 10, 10), (4, 3, 8)]


def ceiling(rate: float, trials: int) -> float:
    return rate + 3.0 * np.sqrt(rate * (1.0 - rate) / trials)


@pytest.mark.parametrize("control", ["fdr", "fwer"])
@pytest.mark.parametrize("shape", list(SHAPES))
@pytest.mark.parametrize(("cells", "n_x", "n_y"), TABLES)
def test_null_tables_err_at_most_alpha(control: str, shape: str, cells: int, n_x: int, n_y: int) -> None:
    rng = np.random.default_rng(zlib.crc32(repr((control, shape, cells, n_x, n_y)).encode()))
    trials = 4000
    x = SHAPES[shape](rng, (trials, cells, n_x))
    y = SHAPES[shape](rng, (trials, cells, n_y))
    labels = simulate_labels(x, y, alpha=ALPHA, control=control)  # type: ignore[arg-type]
    rate = float(np.mean((labels != 0).any(axis=1)))
    assert rate <= ceiling(ALPHA, trials), f"{shape}, {cells} cells, {n_x} v {n_y}: {rate:.4f}"


@pytest.mark.parametrize("control", ["fdr", "fwer"])
def test_the_shipped_table_function_errs_at_most_alpha(control: str) -> None:
    # the same check through verdict_table itself, cell by cell, on 6-cell 5 v 5 tables (the demo's shape)
    rng = np.random.default_rng(21)
    trials = 1500
    errs = 0
    for _ in range(trials):
        cells = {c: (rng.standard_normal(5), rng.standard_normal(5)) for c in range(6)}
        table = verdict_table(cells, alpha=ALPHA, control=control)  # type: ignore[arg-type]
        errs += any(v.label in ("above", "below") for v in table.values())
    assert errs / trials <= ceiling(ALPHA, trials)


def test_wrong_verdicts_with_real_effects_of_both_signs_stay_within_the_stated_error() -> None:
    # a third of the cells better, a third worse, a third equal: a wrong verdict is one on an equal cell
    # or in the wrong direction. FDR: the mean share of wrong among decided cells; FWER: any wrong one.
    rng = np.random.default_rng(4)
    trials, cells, n = 3000, 12, 8
    truth = np.repeat([1, -1, 0], cells // 3)
    x = rng.standard_normal((trials, cells, n)) + 1.2 * truth[None, :, None]
    y = rng.standard_normal((trials, cells, n))
    for control in ("fdr", "fwer"):
        labels = simulate_labels(x, y, alpha=ALPHA, control=control)  # type: ignore[arg-type]
        wrong = (labels != 0) & (labels != truth[None, :])
        if control == "fdr":
            decided = np.maximum((labels != 0).sum(axis=1), 1)
            rate = float(np.mean(wrong.sum(axis=1) / decided))
        else:
            rate = float(np.mean(wrong.any(axis=1)))
        assert rate <= ceiling(ALPHA, trials), (control, rate)
        assert np.mean(labels[:, : cells // 3] == 1) > 0.1  # and it does decide real effects
