from itertools import combinations

import numpy as np
import pytest
from scipy.stats import mannwhitneyu

from adpo_bench.stats import (
    Verdict,
    holm,
    min_achievable_p,
    poi_confidence_interval,
    probability_of_improvement,
    rank_test_pvalues,
    verdict,
    verdict_table,
)

BASELINE = [float(v) for v in range(10)]
CLEARLY_BETTER = [v + 20.0 for v in BASELINE]
MODERATELY_BETTER = [v + 3.5 for v in BASELINE]
FAST = 2000


def brute_force_poi(x: list[float], y: list[float]) -> float:
    wins = sum(1.0 if a > b else 0.5 if a == b else 0.0 for a in x for b in y)
    return wins / (len(x) * len(y))


def enumerated_pvalues(x: list[float], y: list[float]) -> tuple[float, float]:
    pooled = x + y
    observed = brute_force_poi(x, y)
    greater = less = total = 0
    for chosen in combinations(range(len(pooled)), len(x)):
        inside = [pooled[i] for i in chosen]
        outside = [pooled[i] for i in range(len(pooled)) if i not in chosen]
        u = brute_force_poi(inside, outside)
        greater += u >= observed - 1e-12
        less += u <= observed + 1e-12
        total += 1
    return greater / total, less / total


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


def test_poi_matches_pairwise_count_on_random_integer_scores() -> None:
    rng = np.random.default_rng(11)
    for _ in range(20):
        x = list(rng.integers(0, 4, size=rng.integers(1, 9)).astype(float))
        y = list(rng.integers(0, 4, size=rng.integers(1, 9)).astype(float))
        assert probability_of_improvement(x, y) == pytest.approx(brute_force_poi(x, y))


def test_poi_extremes() -> None:
    assert probability_of_improvement(CLEARLY_BETTER, BASELINE) == 1.0
    assert probability_of_improvement(BASELINE, CLEARLY_BETTER) == 0.0
    assert probability_of_improvement(BASELINE, BASELINE) == 0.5


def test_exact_pvalue_under_complete_separation() -> None:
    p_greater, p_less = rank_test_pvalues([6.0, 7.0, 8.0, 9.0, 10.0], [1.0, 2.0, 3.0, 4.0, 5.0])
    assert p_greater == pytest.approx(1 / 252, rel=1e-12)
    assert p_less == pytest.approx(1.0)


def test_exact_pvalues_without_ties_match_enumeration() -> None:
    x, y = [0.3, 2.1, 1.4, 5.0], [0.1, 1.0, 0.2, 3.3, 0.7]
    assert rank_test_pvalues(x, y) == pytest.approx(enumerated_pvalues(x, y))


@pytest.mark.parametrize(("x", "y"), TIED_CASES)
def test_exact_pvalues_with_ties_match_enumeration(x: list[float], y: list[float]) -> None:
    assert rank_test_pvalues(x, y) == pytest.approx(enumerated_pvalues(x, y))


@pytest.mark.parametrize(
    ("x", "y"),
    [([1.0], [1.0, 2.0, 0.0]), ([2.0, 2.0, 3.0], [2.0]), ([1.0], [1.0]), ([0.0, 1.0, 1.0, 4.0], [1.0])],
)
def test_exact_pvalues_with_ties_and_a_single_seed_arm_match_enumeration(x: list[float], y: list[float]) -> None:
    assert rank_test_pvalues(x, y) == pytest.approx(enumerated_pvalues(x, y), abs=1e-12)


def test_exact_pvalues_on_random_tied_scores_match_enumeration() -> None:
    rng = np.random.default_rng(3)
    for _ in range(30):
        x = list(rng.integers(0, 3, size=rng.integers(1, 6)).astype(float))
        y = list(rng.integers(0, 3, size=rng.integers(1, 6)).astype(float))
        assert rank_test_pvalues(x, y) == pytest.approx(enumerated_pvalues(x, y), abs=1e-12), (x, y)


def test_all_tied_values_give_no_evidence() -> None:
    assert rank_test_pvalues([2.0, 2.0, 2.0], [2.0, 2.0]) == pytest.approx((1.0, 1.0))


def test_large_tied_samples_use_normal_approximation() -> None:
    rng = np.random.default_rng(5)
    x = rng.integers(0, 6, size=15).astype(float) + 1.0
    y = rng.integers(0, 6, size=15).astype(float)
    p_greater, p_less = rank_test_pvalues(x, y)
    expected = mannwhitneyu(x, y, alternative="greater", method="asymptotic").pvalue
    assert p_greater == pytest.approx(expected)
    shuffled = np.array([rng.permutation(np.concatenate([x, y])) for _ in range(5000)])
    inside, outside = shuffled[:, :15, None], shuffled[:, None, 15:]
    permuted_poi = ((inside > outside) + 0.5 * (inside == outside)).mean(axis=(1, 2))
    monte_carlo = np.mean(permuted_poi >= probability_of_improvement(x, y) - 1e-12)
    assert p_greater == pytest.approx(monte_carlo, abs=0.03)
    assert 0.0 < p_greater < 1.0 and 0.0 < p_less < 1.0


def test_min_achievable_p() -> None:
    assert min_achievable_p(3, 3) == 0.05
    assert min_achievable_p(5, 5) == pytest.approx(1 / 252)
    assert min_achievable_p(2, 2) == pytest.approx(1 / 6)
    with pytest.raises(ValueError):
        min_achievable_p(0, 4)


def test_holm_hand_worked_example() -> None:
    # sorted: 0.005*4=0.02, 0.01*3=0.03, 0.03*2=0.06, 0.04*1=0.04 -> running max 0.02, 0.03, 0.06, 0.06
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])


def test_holm_is_capped_and_handles_edge_cases() -> None:
    assert holm([0.5, 0.6]) == pytest.approx([1.0, 1.0])
    assert holm([0.04, 0.2, 0.01]) == pytest.approx([0.08, 0.2, 0.03])
    assert holm([0.02]) == [0.02]
    assert holm([]) == []
    with pytest.raises(ValueError):
        holm([0.1, 1.5])


def test_bootstrap_interval_is_reproducible_and_seed_dependent() -> None:
    first = poi_confidence_interval(MODERATELY_BETTER, BASELINE, n_resamples=2000, seed=1)
    assert first == poi_confidence_interval(MODERATELY_BETTER, BASELINE, n_resamples=2000, seed=1)
    assert first != poi_confidence_interval(MODERATELY_BETTER, BASELINE, n_resamples=2000, seed=2)
    low, high = first
    assert 0.0 <= low < probability_of_improvement(MODERATELY_BETTER, BASELINE) < high <= 1.0


def test_bootstrap_interval_under_complete_separation_is_defined() -> None:
    assert poi_confidence_interval(CLEARLY_BETTER, BASELINE, n_resamples=500) == (1.0, 1.0)


def test_clear_separation_is_above() -> None:
    result = verdict(CLEARLY_BETTER, BASELINE, n_resamples=FAST)
    assert result.label == "above"
    assert result.poi == 1.0
    assert result.p_greater == pytest.approx(min_achievable_p(10, 10))


def test_mirrored_separation_is_below() -> None:
    assert verdict(BASELINE, CLEARLY_BETTER, n_resamples=FAST).label == "below"


def test_identical_scores_are_on_par() -> None:
    assert verdict(BASELINE, list(BASELINE), n_resamples=FAST).label == "on par"


def test_draws_from_one_distribution_are_on_par() -> None:
    rng = np.random.default_rng(2024)
    candidate, baseline = rng.normal(0.0, 1.0, size=(2, 10))
    assert verdict(candidate, baseline, n_resamples=FAST).label == "on par"


@pytest.mark.parametrize(
    ("candidate", "baseline"),
    [([5.0, 6.0], [1.0, 2.0]), ([7.0, 8.0, 9.0], [1.0, 2.0, 3.0]), ([9.0], BASELINE)],
)
def test_too_few_seeds_are_insufficient(candidate: list[float], baseline: list[float]) -> None:
    assert verdict(candidate, baseline, n_resamples=FAST).label == "insufficient"


def test_bonferroni_adjustment_in_single_verdict() -> None:
    alone = verdict(MODERATELY_BETTER, BASELINE, n_resamples=FAST)
    assert alone.label == "above"
    corrected = verdict(MODERATELY_BETTER, BASELINE, n_comparisons=4, n_resamples=FAST)
    assert corrected.p_greater_adjusted == pytest.approx(4 * alone.p_greater)
    assert corrected.label == "on par"
    four_each = ([5.0, 6.0, 7.0, 8.0], [1.0, 2.0, 3.0, 4.0])
    assert verdict(*four_each, n_resamples=FAST).label == "above"
    assert verdict(*four_each, n_comparisons=4, n_resamples=FAST).label == "insufficient"


def test_verdict_record_and_text() -> None:
    result = verdict([6.0, 7.0, 8.0, 9.0, 10.0], [1.0, 2.0, 3.0, 4.0, 5.0], n_resamples=FAST)
    assert result.statistic_text() == "PoI 1.00 [1.00, 1.00], p=0.004"
    record = result.as_dict()
    assert record["label"] == "above" and record["n_candidate"] == 5 and record["n_comparisons"] == 1
    assert Verdict(**record) == result
    worse = verdict(BASELINE, CLEARLY_BETTER, n_resamples=FAST)
    assert worse.statistic_text() == "PoI 0.00 [0.00, 0.00], p<0.001"


def test_verdict_table_is_reproducible_and_order_independent() -> None:
    cells = {
        ("hopper", "dppo"): (MODERATELY_BETTER, BASELINE),
        ("walker", "dppo"): (MODERATELY_BETTER, BASELINE),
        ("ant", "dql"): (BASELINE, CLEARLY_BETTER),
    }
    table = verdict_table(cells, n_resamples=FAST)
    assert table == verdict_table(cells, n_resamples=FAST)
    assert table == verdict_table(dict(reversed(cells.items())), n_resamples=FAST)
    hopper, walker = table[("hopper", "dppo")], table[("walker", "dppo")]
    assert (hopper.ci_low, hopper.ci_high) != (walker.ci_low, walker.ci_high)
    assert verdict_table(cells, seed=1, n_resamples=FAST)[("hopper", "dppo")].ci_low != hopper.ci_low


def test_verdict_table_applies_holm_across_cells() -> None:
    cells: dict[str, tuple[list[float], list[float]]] = {"target": (MODERATELY_BETTER, BASELINE)}
    cells.update({f"null-{i}": ([v + 0.5 for v in BASELINE], BASELINE) for i in range(19)})
    table = verdict_table(cells, n_resamples=FAST)
    target = table["target"]
    assert verdict(MODERATELY_BETTER, BASELINE, n_resamples=FAST).label == "above"
    assert target.label == "on par"
    assert target.n_comparisons == 20
    expected = holm([table[key].p_greater for key in cells])
    assert [table[key].p_greater_adjusted for key in cells] == pytest.approx(expected)
    assert all(v.label == "on par" for key, v in table.items() if key != "target")


def test_small_cell_becomes_insufficient_in_a_big_table() -> None:
    five_each = ([6.0, 7.0, 8.0, 9.0, 10.0], [1.0, 2.0, 3.0, 4.0, 5.0])
    assert verdict(*five_each, n_resamples=FAST).label == "above"
    cells = {f"cell-{i}": five_each for i in range(20)}
    assert {v.label for v in verdict_table(cells, n_resamples=FAST).values()} == {"insufficient"}
    pair = dict(list(cells.items())[:2])
    assert {v.label for v in verdict_table(pair, n_resamples=FAST).values()} == {"above"}
