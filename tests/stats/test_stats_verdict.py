from itertools import combinations
from math import comb

import numpy as np
import pytest
from scipy.stats import mannwhitneyu

from adpo_bench.stats import adjusted_p, min_two_sided_p, probability_of_improvement, verdict, verdict_table
from adpo_bench.stats.verdict import (
    decision_level,
    shift_interval,
    simulate_labels,
    two_sided_p,
    u_null_cdf,
    win_counts,
)

BASELINE = [float(v) for v in range(10)]
CLEARLY_BETTER = [v + 20.0 for v in BASELINE]
MODERATELY_BETTER = [v + 3.5 for v in BASELINE]


def brute_force_poi(x: list[float], y: list[float]) -> float:
    wins = sum(1.0 if a > b else 0.5 if a == b else 0.0 for a in x for b in y)
    return wins / (len(x) * len(y))


def enumerated_u_cdf(n_x: int, n_y: int) -> list[float]:
    """P(U <= u) by listing every way to place x's values among the pooled ranks."""
    counts = [0] * (n_x * n_y + 1)
    for chosen in combinations(range(n_x + n_y), n_x):
        wins = sum(sum(1 for j in range(n_x + n_y) if j not in chosen and j < i) for i in chosen)
        counts[wins] += 1
    return list(np.cumsum(counts) / comb(n_x + n_y, n_x))


TIED_CASES = [
    ([1.0, 2.0, 2.0, 3.0], [2.0, 2.0, 1.0, 0.0, 5.0]),
    ([1.0, 1.0, 1.0], [1.0, 1.0, 2.0]),
    ([0.5, 0.5, 0.7, 0.9, 0.9], [0.5, 0.7, 0.7, 0.1]),
]


@pytest.mark.parametrize(("x", "y"), TIED_CASES)
def test_poi_matches_pairwise_count_with_ties(x: list[float], y: list[float]) -> None:
    assert probability_of_improvement(x, y) == pytest.approx(brute_force_poi(x, y))
    u_statistic = mannwhitneyu(x, y, method="asymptotic").statistic
    assert probability_of_improvement(x, y) == pytest.approx(u_statistic / (len(x) * len(y)))


def test_poi_extremes() -> None:
    assert probability_of_improvement(CLEARLY_BETTER, BASELINE) == 1.0
    assert probability_of_improvement(BASELINE, CLEARLY_BETTER) == 0.0
    assert probability_of_improvement(BASELINE, BASELINE) == 0.5


@pytest.mark.parametrize(("n_x", "n_y"), [(1, 1), (1, 4), (3, 3), (4, 5), (5, 5)])
def test_null_distribution_of_u_equals_enumeration(n_x: int, n_y: int) -> None:
    assert u_null_cdf(n_x, n_y) == pytest.approx(enumerated_u_cdf(n_x, n_y), abs=1e-12)


def test_two_sided_p_equals_scipys_exact_test_without_ties() -> None:
    rng = np.random.default_rng(3)
    for n_x, n_y in [(5, 5), (3, 7), (10, 10), (1, 4), (12, 9)]:
        for _ in range(25):
            x, y = rng.normal(size=n_x), rng.normal(size=n_y) + rng.normal()
            greater, less = win_counts(x, y)
            expected = mannwhitneyu(x, y, alternative="two-sided", method="exact").pvalue
            assert float(two_sided_p(greater, less, n_x, n_y)) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(("x", "y"), TIED_CASES)
def test_ties_count_against_a_verdict(x: list[float], y: list[float]) -> None:
    # the p with ties is at least the exact permutation p of the mid-rank statistic (never smaller)
    greater, less = win_counts(x, y)
    ours = float(two_sided_p(greater, less, len(x), len(y)))
    permutation = mannwhitneyu(x, y, alternative="two-sided", method="exact").pvalue
    assert ours >= permutation - 1e-12


def test_min_two_sided_p() -> None:
    assert min_two_sided_p(5, 5) == pytest.approx(2 / 252)
    assert min_two_sided_p(3, 3) == pytest.approx(0.1)
    assert min_two_sided_p(1, 1) == 1.0
    with pytest.raises(ValueError, match="positive"):
        min_two_sided_p(0, 4)


def test_benjamini_hochberg_and_bonferroni_hand_worked() -> None:
    p = [0.01, 0.04, 0.03, 0.005]
    # BH: sorted 0.005, 0.01, 0.03, 0.04 -> 0.02, 0.02, 0.04, 0.04
    assert adjusted_p(p, "fdr") == pytest.approx([0.02, 0.04, 0.04, 0.02])
    assert adjusted_p(p, "fwer") == pytest.approx([0.04, 0.16, 0.12, 0.02])
    assert adjusted_p([0.9, 0.95], "fdr") == pytest.approx([0.95, 0.95])
    # BH rejects every p <= R alpha / m: here R = 4 at alpha 0.05 (0.04 <= 4 * 0.05 / 4)
    assert float(decision_level(p, 0.05, "fdr")) == pytest.approx(0.05)
    assert float(decision_level([0.2, 0.3], 0.05, "fdr")) == pytest.approx(0.025)  # none: alpha / m


def test_clear_effects_are_decided_in_their_direction() -> None:
    above = verdict(CLEARLY_BETTER, BASELINE)
    assert above.label == "above" and above.poi == 1.0 and above.shift == 20.0
    assert above.p_value == pytest.approx(2 / comb(20, 10))
    assert verdict(BASELINE, CLEARLY_BETTER).label == "below"
    assert verdict(BASELINE, list(BASELINE)).label == "on par"


def test_too_few_seeds_is_insufficient_whatever_the_scores() -> None:
    assert verdict([10.0, 11.0, 12.0], [0.0, 1.0, 2.0]).label == "insufficient"  # min p 0.1 > 0.05
    assert verdict([10.0], [0.0, 1.0, 2.0, 3.0, 4.0]).label == "insufficient"
    four_each = ([5.0, 6.0, 7.0, 8.0], [1.0, 2.0, 3.0, 4.0])  # min p 2/70 = 0.029
    assert verdict(*four_each).label == "above"
    bonferroni = verdict_table({k: four_each for k in range(2)}, control="fwer")
    assert {v.label for v in bonferroni.values()} == {"insufficient"}
    # with the false discovery rate both can be decided: each p 0.029 <= 2 * 0.05 / 2
    assert {v.label for v in verdict_table({k: four_each for k in range(2)}).values()} == {"above"}


def test_the_interval_excludes_zero_exactly_when_a_cell_is_decided() -> None:
    rng = np.random.default_rng(5)
    for trial in range(300):
        m = int(rng.integers(1, 7))
        n = int(rng.integers(2, 9))
        ties = trial % 3 == 0
        cells = {}
        for i in range(m):
            x, y = rng.normal(size=n) + rng.choice([0.0, 1.5, -1.5]), rng.normal(size=n)
            cells[i] = (np.round(x) if ties else x, np.round(y) if ties else y)
        for control in ("fdr", "fwer"):
            for key, v in verdict_table(cells, control=control).items():
                decided = v.label in ("above", "below")
                assert decided == (v.shift_low > 0 or v.shift_high < 0), (cells[key], v)
                if decided:
                    assert (v.label == "above") == (v.shift_low > 0)


def test_the_interval_covers_the_true_shift_at_its_level() -> None:
    rng = np.random.default_rng(8)
    misses = 0
    trials = 2000
    for _ in range(trials):
        x, y = rng.normal(size=6) + 0.7, rng.normal(size=6)
        low, high = shift_interval(x, y, 0.05)
        misses += not low <= 0.7 <= high
    # exact (conservative by discreteness): miss rate at most 0.05 within Monte-Carlo error
    assert misses / trials <= 0.05 + 3 * np.sqrt(0.05 * 0.95 / trials)


def test_the_interval_level_follows_the_procedure() -> None:
    cells = {"a": (CLEARLY_BETTER, BASELINE), "b": (BASELINE, list(BASELINE)), "c": (MODERATELY_BETTER, BASELINE)}
    fdr = verdict_table(cells)
    decided = sum(v.label in ("above", "below") for v in fdr.values())
    assert decided == 2
    assert [v.level for v in fdr.values()] == pytest.approx([1 - decided * 0.05 / 3] * 3)
    fwer = verdict_table(cells, control="fwer")
    assert [v.level for v in fwer.values()] == pytest.approx([1 - 0.05 / 3] * 3)


def test_verdict_table_is_independent_of_cell_order() -> None:
    cells = {("hopper", "dppo"): (MODERATELY_BETTER, BASELINE), ("walker", "dppo"): (BASELINE, CLEARLY_BETTER)}
    assert verdict_table(cells) == verdict_table(dict(reversed(cells.items())))


def test_statistic_text() -> None:
    text = verdict([6.0, 7.0, 8.0, 9.0, 10.0], [1.0, 2.0, 3.0, 4.0, 5.0]).statistic_text()
    # pairwise differences 1..9; P(U <= 2) = 4/252 <= 0.025 < P(U <= 3): the 3rd smallest and 3rd largest
    assert text == "PoI 1.00, shift +5 [+2, +8] (95.0 %), p=0.008"


def test_simulated_labels_equal_the_tables_labels() -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(size=(40, 4, 6)) + rng.choice([0.0, 2.0, -2.0], size=(40, 4, 1))
    y = rng.normal(size=(40, 4, 6))
    for control in ("fdr", "fwer"):
        simulated = simulate_labels(x, y, control=control)
        for t in range(40):
            table = verdict_table({c: (x[t, c], y[t, c]) for c in range(4)}, control=control)
            sign = {"above": 1, "below": -1, "on par": 0, "insufficient": 0}
            assert [sign[table[c].label] for c in range(4)] == list(simulated[t])


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="alpha"):
        verdict(BASELINE, BASELINE, alpha=1.5)
    with pytest.raises(ValueError, match="control"):
        verdict(BASELINE, BASELINE, control="holm")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="finite"):
        verdict([1.0, float("nan")], BASELINE)
