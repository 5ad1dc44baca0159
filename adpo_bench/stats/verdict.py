"""Verdicts: is a candidate arm above, on par with, or below the baseline, cell by cell of a table?

The rule (the README's "How a verdict is decided" gives the reasoning):

* **Test.** Per cell, the exact two-sided Mann–Whitney test of "both arms' scores come from one
  distribution", with ties counted against a verdict: ``greater`` counts the seed pairs the candidate
  wins outright, ``less`` those it loses, and p = 2 P(U >= max(greater, less)) under the null
  distribution of U without ties (capped at 1). Without ties this is the exact test; with ties it is
  conservative (breaking the ties at random could only make a count larger).
* **Family and error.** One family per verdict table: every cell of one candidate arm against the
  baseline. ``control = "fdr"`` (the default) is Benjamini–Hochberg at ``alpha`` over the family,
  which bounds the expected share of wrong verdicts (a verdict on a cell without an effect, or in the
  wrong direction) by ``alpha`` when cells are independent; ``"fwer"`` is Bonferroni, which bounds the
  chance of any wrong verdict by ``alpha`` under any dependence.
* **Interval.** The shift of the candidate over the baseline (Hodges–Lehmann estimate, in the
  score's units) with the exact distribution-free interval that inverts the same test at the level the
  procedure used: 1 - R alpha / m for Benjamini–Hochberg with R verdicts in m cells (Benjamini and
  Yekutieli's false-coverage-rate adjustment), 1 - alpha / m for Bonferroni. A cell gets a verdict
  exactly when its interval excludes 0, and the direction is the interval's side.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Hashable, Mapping
from typing import Any, Literal, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adpo_bench.stats._common import FloatArray, Scores, as_sample, poi_rows

Label = Literal["above", "on par", "below", "insufficient"]
Control = Literal["fdr", "fwer"]
CONTROLS: tuple[Control, ...] = ("fdr", "fwer")
CONTROL_TEXT = {
    "fdr": "false discovery rate (Benjamini–Hochberg)",
    "fwer": "family-wise error rate (Bonferroni)",
}
K = TypeVar("K", bound=Hashable)


def probability_of_improvement(x: Scores, y: Scores) -> float:
    """P(X > Y) + 0.5 P(X = Y) over all seed pairs, i.e. the Mann–Whitney U of ``x`` over n_x n_y."""
    return float(poi_rows(as_sample(x, "x"), as_sample(y, "y")))


@functools.lru_cache(maxsize=256)
def _u_cdf(n_x: int, n_y: int) -> FloatArray:
    """P(U <= u) for u = 0 .. n_x n_y, U the Mann–Whitney count of one arm's wins without ties.

    The recursion conditions on which arm holds the largest pooled value: with probability
    n_x / (n_x + n_y) it is one of x's, which then beats all n_y values of y.
    """
    pmf: dict[tuple[int, int], FloatArray] = {}
    for i in range(n_x + 1):
        for j in range(n_y + 1):
            if i == 0 or j == 0:
                pmf[i, j] = np.ones(1)
                continue
            out = np.zeros(i * j + 1)
            out[j:] += i / (i + j) * pmf[i - 1, j]
            out[: (i * (j - 1)) + 1] += j / (i + j) * pmf[i, j - 1]
            pmf[i, j] = out
    cdf = np.cumsum(pmf[n_x, n_y])
    cdf[-1] = 1.0
    return cdf


def u_null_cdf(n_x: int, n_y: int) -> FloatArray:
    """A copy of the exact null CDF of the Mann–Whitney U for arms of ``n_x`` and ``n_y`` values."""
    _check_sizes(n_x, n_y)
    return _u_cdf(n_x, n_y).copy()


def _check_sizes(n_x: int, n_y: int) -> None:
    if n_x < 1 or n_y < 1:
        raise ValueError(f"arm sizes must be positive, got {n_x} and {n_y}")


def win_counts(x: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Seed pairs the candidate wins and loses outright, over the last axis (leading axes broadcast)."""
    xs = np.asarray(x, dtype=np.float64)[..., :, None]
    ys = np.asarray(y, dtype=np.float64)[..., None, :]
    return (xs > ys).sum(axis=(-2, -1)), (xs < ys).sum(axis=(-2, -1))


def two_sided_p(greater: ArrayLike, less: ArrayLike, n_x: int, n_y: int) -> FloatArray:
    """The test's two-sided p from the win counts; ``P(U >= c)`` is read as ``P(U <= N - c)`` (symmetry)."""
    _check_sizes(n_x, n_y)
    cdf = _u_cdf(n_x, n_y)
    pairs = n_x * n_y
    extreme = np.maximum(np.asarray(greater), np.asarray(less))
    return np.asarray(np.minimum(1.0, 2.0 * cdf[pairs - extreme]), dtype=np.float64)


def min_two_sided_p(n_x: int, n_y: int) -> float:
    """The smallest p any outcome can reach with these arm sizes: 2 / C(n_x + n_y, n_x), capped at 1."""
    _check_sizes(n_x, n_y)
    return min(1.0, 2.0 / math.comb(n_x + n_y, n_x))


def adjusted_p(pvalues: ArrayLike, control: Control) -> FloatArray:
    """Benjamini–Hochberg (``fdr``) or Bonferroni (``fwer``) adjusted p-values over the last axis."""
    raw = np.asarray(pvalues, dtype=np.float64)
    if raw.size and (np.any(np.isnan(raw)) or np.any((raw < 0.0) | (raw > 1.0))):
        raise ValueError("p-values must lie in [0, 1]")
    m = raw.shape[-1]
    if control == "fwer":
        return np.asarray(np.minimum(1.0, raw * m), dtype=np.float64)
    if control != "fdr":
        raise ValueError(f"control must be one of {CONTROLS}, got {control!r}")
    order = np.argsort(raw, axis=-1, kind="stable")
    ranked = np.take_along_axis(raw, order, axis=-1) * m / np.arange(1, m + 1)
    stepped = np.minimum(1.0, np.flip(np.minimum.accumulate(np.flip(ranked, axis=-1), axis=-1), axis=-1))
    out = np.empty_like(raw)
    np.put_along_axis(out, order, stepped, axis=-1)
    return out


def decision_level(pvalues: ArrayLike, alpha: float, control: Control) -> FloatArray:
    """The per-cell level alpha' the procedure rejects at (``p <= alpha'``), one per table (last axis).

    Bonferroni: alpha / m. Benjamini–Hochberg: R alpha / m with R = max{k : p_(k) <= k alpha / m},
    and alpha / m where R = 0 (then no p reaches it, and it is the false-coverage-rate level too).
    """
    raw = np.asarray(pvalues, dtype=np.float64)
    m = raw.shape[-1]
    if control == "fwer":
        return np.full(raw.shape[:-1], alpha / m)
    ordered = np.sort(raw, axis=-1)
    passes = ordered <= np.arange(1, m + 1) * alpha / m
    last = np.where(passes.any(axis=-1), m - np.argmax(np.flip(passes, axis=-1), axis=-1), 1)
    return np.asarray(last * alpha / m, dtype=np.float64)


def shift_interval(x: FloatArray, y: FloatArray, level_alpha: float) -> tuple[float, float]:
    """The exact interval for the shift x - y that inverts the test at ``level_alpha`` (two-sided).

    With D the sorted pairwise differences and k - 1 the largest u with P(U <= u) <= level_alpha / 2,
    it is [D_(k), D_(N + 1 - k)] (Moses); no such u: the whole line.
    """
    cdf = _u_cdf(x.size, y.size)
    k = int(np.count_nonzero(cdf <= level_alpha / 2.0))
    if k == 0:
        return -math.inf, math.inf
    differences = np.sort((x[:, None] - y[None, :]).ravel())
    return float(differences[k - 1]), float(differences[differences.size - k])


def best_case_level(m: int, alpha: float, control: Control) -> float:
    """The largest per-cell level a table of m cells can reject at: alpha (fdr, all m decided), alpha/m."""
    return alpha if control == "fdr" else alpha / m


@dataclasses.dataclass(frozen=True)
class Verdict:
    """One cell of a verdict table; ``shift_*`` is in the score's units, ``level`` the interval's."""

    label: Label
    poi: float
    shift: float
    shift_low: float
    shift_high: float
    level: float
    p_value: float
    p_adjusted: float
    n_candidate: int
    n_baseline: int
    alpha: float
    n_comparisons: int
    control: Control

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def statistic_text(self) -> str:
        """E.g. ``"PoI 0.84, shift +0.052 [+0.010, +0.091] (99.2 %), p=0.004"`` (the adjusted p)."""
        p = self.p_adjusted
        p_text = "p<0.001" if p < 0.001 else f"p={p:.3f}"
        interval = f"[{_signed(self.shift_low)}, {_signed(self.shift_high)}]"
        return f"PoI {self.poi:.2f}, shift {_signed(self.shift)} {interval} ({100 * self.level:.1f} %), {p_text}"


def _signed(value: float) -> str:
    if math.isinf(value):
        return "+inf" if value > 0 else "-inf"
    return f"{value:+.3g}"


@dataclasses.dataclass(frozen=True)
class _Cell:
    x: FloatArray
    y: FloatArray
    greater: int
    less: int
    p: float


def _measure(candidate: Scores, baseline: Scores) -> _Cell:
    x = as_sample(candidate, "candidate")
    y = as_sample(baseline, "baseline")
    greater, less = win_counts(x, y)
    return _Cell(x, y, int(greater), int(less), float(two_sided_p(greater, less, x.size, y.size)))


def _label(cell: _Cell, level: float, best_level: float) -> Label:
    if min_two_sided_p(cell.x.size, cell.y.size) > best_level:
        return "insufficient"
    if cell.p <= level:
        return "above" if cell.greater > cell.less else "below"
    return "on par"


def _check(alpha: float, control: str) -> None:
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must lie in (0, 1), got {alpha}")
    if control not in CONTROLS:
        raise ValueError(f"control must be one of {CONTROLS}, got {control!r}")


def verdict_table(
    cells: Mapping[K, tuple[Scores, Scores]],
    *,
    alpha: float = 0.05,
    control: Control = "fdr",
) -> dict[K, Verdict]:
    """Verdicts for every ``(candidate, baseline)`` cell of one table, the table being the family.

    * "insufficient": no outcome at the cell's seed counts could be decided, even in the best case
      (every cell of the table as extreme as possible).
    * "above" / "below": the cell's p is at most the procedure's level (its interval excludes 0);
      the direction is the side the candidate wins.
    * otherwise "on par".

    Deterministic (no resampling): the same scores give the same table in any cell order.
    """
    _check(alpha, control)
    keys = list(cells)
    if not keys:
        return {}
    measured = [_measure(*cells[key]) for key in keys]
    pvalues = np.array([c.p for c in measured])
    level = float(decision_level(pvalues, alpha, control))
    adjusted = adjusted_p(pvalues, control)
    best = best_case_level(len(keys), alpha, control)
    out: dict[K, Verdict] = {}
    for key, cell, p_adjusted in zip(keys, measured, adjusted, strict=True):
        low, high = shift_interval(cell.x, cell.y, level)
        out[key] = Verdict(
            label=_label(cell, level, best),
            poi=probability_of_improvement(cell.x, cell.y),
            shift=float(np.median(np.subtract.outer(cell.x, cell.y))),
            shift_low=low,
            shift_high=high,
            level=1.0 - level,
            p_value=cell.p,
            p_adjusted=float(p_adjusted),
            n_candidate=cell.x.size,
            n_baseline=cell.y.size,
            alpha=alpha,
            n_comparisons=len(keys),
            control=control,
        )
    return out


def verdict(candidate: Scores, baseline: Scores, *, alpha: float = 0.05, control: Control = "fdr") -> Verdict:
    """The verdict of a table of one cell."""
    return verdict_table({0: (candidate, baseline)}, alpha=alpha, control=control)[0]


def simulate_labels(x: ArrayLike, y: ArrayLike, *, alpha: float = 0.05, control: Control = "fdr") -> NDArray[np.int8]:
    """Labels of many tables at once: ``x`` (tables, cells, n_x) and ``y`` (tables, cells, n_y) give
    (tables, cells) of +1 above, -1 below, 0 otherwise, by the same rule as :func:`verdict_table`.

    For calibration and power simulations; every cell of a table has the same seed counts.
    """
    _check(alpha, control)
    xs, ys = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    n_x, n_y, m = xs.shape[-1], ys.shape[-1], xs.shape[-2]
    greater, less = win_counts(xs, ys)
    p = two_sided_p(greater, less, n_x, n_y)
    if min_two_sided_p(n_x, n_y) > best_case_level(m, alpha, control):
        return np.zeros(p.shape, dtype=np.int8)
    decided = p <= decision_level(p, alpha, control)[..., None]
    return np.asarray(decided * np.sign(greater - less), dtype=np.int8)
