"""Per-cell comparison of a candidate arm against a baseline arm from a few seeds each.

Effect size is the probability of improvement (PoI), P(X > Y) + P(X = Y) / 2, with a percentile
bootstrap interval; significance comes from one-sided Mann–Whitney rank tests, corrected for the
number of cells compared.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Hashable, Mapping
from typing import Any, Literal, TypeVar

import numpy as np
from scipy.stats import PermutationMethod, mannwhitneyu, rankdata

from adpo_bench.stats._common import (
    FloatArray,
    Scores,
    as_sample,
    bootstrap_poi,
    check_confidence,
    derived_seed,
    percentile_interval,
    poi_rows,
)

Label = Literal["above", "on par", "below", "insufficient"]
K = TypeVar("K", bound=Hashable)

MAX_ENUMERATED_SPLITS = 200_000


def probability_of_improvement(x: Scores, y: Scores) -> float:
    """P(X > Y) + 0.5 P(X = Y) over all seed pairs, i.e. the Mann–Whitney U of ``x`` over n_x n_y."""
    return float(poi_rows(as_sample(x, "x"), as_sample(y, "y")))


def poi_confidence_interval(
    x: Scores,
    y: Scores,
    *,
    confidence: float = 0.95,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of the PoI, resampling each arm's seeds independently.

    The percentile method stays defined under complete separation (every replicate gives 1.0),
    where BCa intervals are undefined.
    """
    check_confidence(confidence, n_resamples)
    rng = np.random.default_rng(seed)
    samples = bootstrap_poi(as_sample(x, "x"), as_sample(y, "y"), n_resamples, rng)
    return percentile_interval(samples, confidence)


def rank_test_pvalues(x: Scores, y: Scores) -> tuple[float, float]:
    """One-sided Mann–Whitney p-values ``(p_greater, p_less)`` of ``x`` (candidate) vs ``y`` (baseline).

    ``p_greater`` tests "x is stochastically greater than y", ``p_less`` the reverse.

    * No ties in the pooled sample: scipy's exact null distribution of U.
    * Ties, at most ``MAX_ENUMERATED_SPLITS`` ways to split the pooled values into the two arms:
      the exact permutation test on the mid-rank U, every split enumerated
      (``PermutationMethod(n_resamples=inf)``); an arm of one seed, which scipy's permutation test
      refuses, is counted directly: each pooled value in turn is that seed.
    * Ties and more splits than that: scipy's normal approximation with tie and continuity correction.
    """
    candidate = as_sample(x, "x")
    baseline = as_sample(y, "y")
    pooled = np.concatenate([candidate, baseline])
    if np.unique(pooled).size == pooled.size:
        return _scipy_pvalues(candidate, baseline, "exact")
    if math.comb(pooled.size, candidate.size) > MAX_ENUMERATED_SPLITS:
        return _scipy_pvalues(candidate, baseline, "asymptotic")
    if min(candidate.size, baseline.size) == 1:
        return _single_seed_pvalues(pooled, candidate.size)
    return _scipy_pvalues(candidate, baseline, PermutationMethod(n_resamples=np.inf))


def _scipy_pvalues(candidate: FloatArray, baseline: FloatArray, method: str | PermutationMethod) -> tuple[float, float]:
    greater = mannwhitneyu(candidate, baseline, alternative="greater", method=method).pvalue
    less = mannwhitneyu(candidate, baseline, alternative="less", method=method).pvalue
    return float(greater), float(less)


def _single_seed_pvalues(pooled: FloatArray, n_x: int) -> tuple[float, float]:
    """The exact permutation p-values when one arm holds a single value: U of the candidate grows
    with the candidate's mid-rank, or falls with the single baseline value's."""
    ranks = rankdata(pooled)
    if n_x == 1:
        return float(np.mean(ranks >= ranks[0])), float(np.mean(ranks <= ranks[0]))
    return float(np.mean(ranks <= ranks[-1])), float(np.mean(ranks >= ranks[-1]))


def min_achievable_p(n_x: int, n_y: int) -> float:
    """Smallest one-sided rank-test p-value possible with these arm sizes: 1 / C(n_x + n_y, n_x)."""
    if n_x < 1 or n_y < 1:
        raise ValueError(f"arm sizes must be positive, got {n_x} and {n_y}")
    return 1.0 / math.comb(n_x + n_y, n_x)


def holm(pvalues: Scores) -> list[float]:
    """Holm–Bonferroni step-down adjusted p-values, monotone in the raw order, capped at 1, input order."""
    raw = np.asarray(pvalues, dtype=np.float64)
    if raw.ndim != 1:
        raise ValueError("pvalues must be one-dimensional")
    if np.any(np.isnan(raw)) or np.any((raw < 0.0) | (raw > 1.0)):
        raise ValueError("pvalues must lie in [0, 1]")
    order = np.argsort(raw, kind="stable")
    multipliers = raw.size - np.arange(raw.size)
    stepped = np.minimum(1.0, np.maximum.accumulate(multipliers * raw[order]))
    adjusted = np.empty_like(raw)
    adjusted[order] = stepped
    return [float(p) for p in adjusted]


@dataclasses.dataclass(frozen=True)
class Verdict:
    """Outcome of one candidate-vs-baseline comparison; p-values are one-sided."""

    label: Label
    poi: float
    ci_low: float
    ci_high: float
    p_greater: float
    p_less: float
    p_greater_adjusted: float
    p_less_adjusted: float
    n_candidate: int
    n_baseline: int
    alpha: float
    n_comparisons: int

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def statistic_text(self) -> str:
        """E.g. ``"PoI 0.84 [0.60, 1.00], p=0.004"``.

        The p shown is the adjusted one-sided p-value in the direction of the point estimate
        (``p_greater_adjusted`` when PoI >= 0.5, else ``p_less_adjusted``).
        """
        p = self.p_greater_adjusted if self.poi >= 0.5 else self.p_less_adjusted
        p_text = "p<0.001" if p < 0.001 else f"p={p:.3f}"
        return f"PoI {self.poi:.2f} [{self.ci_low:.2f}, {self.ci_high:.2f}], {p_text}"


@dataclasses.dataclass(frozen=True)
class _Measurement:
    poi: float
    ci_low: float
    ci_high: float
    p_greater: float
    p_less: float
    n_candidate: int
    n_baseline: int


def _measure(
    candidate: Scores,
    baseline: Scores,
    *,
    confidence: float,
    n_resamples: int,
    seed: int,
) -> _Measurement:
    x = as_sample(candidate, "candidate")
    y = as_sample(baseline, "baseline")
    ci_low, ci_high = poi_confidence_interval(x, y, confidence=confidence, n_resamples=n_resamples, seed=seed)
    p_greater, p_less = rank_test_pvalues(x, y)
    return _Measurement(
        poi=probability_of_improvement(x, y),
        ci_low=ci_low,
        ci_high=ci_high,
        p_greater=p_greater,
        p_less=p_less,
        n_candidate=x.size,
        n_baseline=y.size,
    )


def _label(
    measured: _Measurement,
    p_greater_adjusted: float,
    p_less_adjusted: float,
    alpha: float,
    n_comparisons: int,
) -> Label:
    n_c, n_b = measured.n_candidate, measured.n_baseline
    if min(n_c, n_b) < 2 or min_achievable_p(n_c, n_b) * n_comparisons >= alpha:
        return "insufficient"
    if measured.ci_low > 0.5 and p_greater_adjusted < alpha:
        return "above"
    if measured.ci_high < 0.5 and p_less_adjusted < alpha:
        return "below"
    return "on par"


def _conclude(
    measured: _Measurement,
    p_greater_adjusted: float,
    p_less_adjusted: float,
    alpha: float,
    n_comparisons: int,
) -> Verdict:
    return Verdict(
        label=_label(measured, p_greater_adjusted, p_less_adjusted, alpha, n_comparisons),
        poi=measured.poi,
        ci_low=measured.ci_low,
        ci_high=measured.ci_high,
        p_greater=measured.p_greater,
        p_less=measured.p_less,
        p_greater_adjusted=p_greater_adjusted,
        p_less_adjusted=p_less_adjusted,
        n_candidate=measured.n_candidate,
        n_baseline=measured.n_baseline,
        alpha=alpha,
        n_comparisons=n_comparisons,
    )


def _check_alpha(alpha: float) -> None:
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must lie in (0, 1), got {alpha}")


def verdict(
    candidate: Scores,
    baseline: Scores,
    *,
    alpha: float = 0.05,
    n_comparisons: int = 1,
    seed: int = 0,
    confidence: float = 0.95,
    n_resamples: int = 10_000,
) -> Verdict:
    """Label one comparison "above", "on par", "below" or "insufficient".

    * "insufficient": an arm has fewer than 2 seeds, or ``min_achievable_p * n_comparisons >= alpha``,
      so no outcome could be significant after correction.
    * "above": bootstrap ``ci_low > 0.5`` and adjusted ``p_greater < alpha``.
    * "below": bootstrap ``ci_high < 0.5`` and adjusted ``p_less < alpha``.
    * otherwise "on par".

    Standing alone, the adjustment is Bonferroni, ``min(1, p * n_comparisons)`` (Holm's first step);
    use :func:`verdict_table` to apply the full Holm procedure across a table of cells.
    """
    _check_alpha(alpha)
    if n_comparisons < 1:
        raise ValueError(f"n_comparisons must be positive, got {n_comparisons}")
    measured = _measure(candidate, baseline, confidence=confidence, n_resamples=n_resamples, seed=seed)
    p_greater_adjusted = min(1.0, measured.p_greater * n_comparisons)
    p_less_adjusted = min(1.0, measured.p_less * n_comparisons)
    return _conclude(measured, p_greater_adjusted, p_less_adjusted, alpha, n_comparisons)


def verdict_table(
    cells: Mapping[K, tuple[Scores, Scores]],
    *,
    alpha: float = 0.05,
    seed: int = 0,
    confidence: float = 0.95,
    n_resamples: int = 10_000,
) -> dict[K, Verdict]:
    """Verdicts for every ``(candidate, baseline)`` cell, Holm-corrected across the whole table.

    With m cells, each direction's raw p-values are Holm-adjusted separately over the m cells, and each
    cell is labelled as in :func:`verdict` with ``n_comparisons = m``. Each cell's bootstrap seed is a
    SHA-256 derivation of ``seed`` and ``repr(key)``, so the table is reproducible, independent of cell
    order, and cells do not share resamples.
    """
    _check_alpha(alpha)
    keys = list(cells)
    measured = [
        _measure(
            *cells[key],
            confidence=confidence,
            n_resamples=n_resamples,
            seed=derived_seed(seed, key),
        )
        for key in keys
    ]
    greater_adjusted = holm([m.p_greater for m in measured])
    less_adjusted = holm([m.p_less for m in measured])
    return {
        key: _conclude(cell, p_g, p_l, alpha, len(keys))
        for key, cell, p_g, p_l in zip(keys, measured, greater_adjusted, less_adjusted, strict=True)
    }
