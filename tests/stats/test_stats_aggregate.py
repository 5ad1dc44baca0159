from collections.abc import Mapping

import numpy as np
import pytest

from adpo_bench.stats import (
    aggregate_iqm,
    average_poi,
    iqm,
    probability_of_improvement,
    stratified_bootstrap_ci,
)


def _scores() -> dict[str, list[float]]:
    rng = np.random.default_rng(7)
    return {
        "hopper": list(rng.normal(1.0, 0.3, size=8)),
        "walker": list(rng.normal(5.0, 1.0, size=6)),
        "ant": list(rng.normal(-2.0, 0.5, size=10)),
    }


def _mean_of_walker(samples: Mapping[str, np.ndarray]) -> float:
    return float(samples["walker"].mean())


def _grand_mean(samples: Mapping[str, np.ndarray]) -> float:
    return float(np.concatenate(list(samples.values())).mean())


def test_iqm_matches_hand_computation() -> None:
    values = [9.0, -4.0, 3.0, 100.0, 2.0, 5.0, 1.0, 7.0]
    middle = sorted(values)[2:6]
    assert iqm(values) == pytest.approx(sum(middle) / 4)
    grid = np.array([[12.0, 1.0, 5.0, 3.0], [8.0, 2.0, 11.0, 7.0], [4.0, 10.0, 6.0, 9.0]])
    assert iqm(grid) == pytest.approx(np.mean(np.sort(grid.ravel())[3:9]))


def test_stratified_bootstrap_resamples_within_each_task() -> None:
    scores = _scores()
    sizes: set[tuple[int, ...]] = set()

    def record(samples: Mapping[str, np.ndarray]) -> float:
        sizes.add(tuple(len(samples[task]) for task in scores))
        return _mean_of_walker(samples)

    low, high = stratified_bootstrap_ci(scores, record, n_resamples=300, seed=1)
    assert sizes == {(8, 6, 10)}
    assert min(scores["walker"]) <= low <= high <= max(scores["walker"])


def test_stratified_bootstrap_is_reproducible_and_seed_dependent() -> None:
    scores = _scores()
    first = stratified_bootstrap_ci(scores, _grand_mean, n_resamples=500, seed=3)
    assert first == stratified_bootstrap_ci(scores, _grand_mean, n_resamples=500, seed=3)
    assert first == stratified_bootstrap_ci(dict(reversed(scores.items())), _grand_mean, n_resamples=500, seed=3)
    assert first != stratified_bootstrap_ci(scores, _grand_mean, n_resamples=500, seed=4)


def test_aggregate_iqm_point_and_interval() -> None:
    scores = _scores()
    point, low, high = aggregate_iqm(scores, n_resamples=500, seed=0)
    assert point == pytest.approx(iqm(np.concatenate([np.asarray(v) for v in scores.values()])))
    assert low < point < high
    assert (point, low, high) == aggregate_iqm(scores, n_resamples=500, seed=0)


def test_average_poi_point_is_mean_of_task_pois() -> None:
    pairs = {
        "hopper": ([3.0, 4.0, 5.0, 2.0], [1.0, 2.0, 3.0]),
        "walker": ([1.0, 1.0, 2.0], [1.0, 3.0, 0.0, 2.0]),
    }
    point, low, high = average_poi(pairs, n_resamples=500, seed=0)
    expected = np.mean([probability_of_improvement(x, y) for x, y in pairs.values()])
    assert point == pytest.approx(expected)
    assert 0.0 <= low <= point <= high <= 1.0
    assert (point, low, high) == average_poi(pairs, n_resamples=500, seed=0)
    assert (low, high) != average_poi(pairs, n_resamples=500, seed=1)[1:]


def test_average_poi_complete_separation_is_degenerate_at_one() -> None:
    pairs = {"a": ([5.0, 6.0, 7.0], [1.0, 2.0]), "b": ([10.0, 11.0], [0.0, 1.0, 2.0])}
    assert average_poi(pairs, n_resamples=200) == (1.0, 1.0, 1.0)


def test_aggregates_reject_empty_input() -> None:
    with pytest.raises(ValueError):
        aggregate_iqm({})
    with pytest.raises(ValueError):
        average_poi({"a": ([], [1.0])})
    with pytest.raises(ValueError):
        iqm([])


def test_vectorized_statistic_gives_the_same_interval():
    scores = {"a": [0.1, 0.5, 0.9, 0.3], "b": [1.0, 2.0, 1.5]}

    def pooled_mean(s):
        return float(np.mean(np.concatenate(list(s.values()))))

    def pooled_mean_rows(s):
        return np.concatenate(list(s.values()), axis=1).mean(axis=1)

    one = stratified_bootstrap_ci(scores, pooled_mean, n_resamples=400, seed=2)
    many = stratified_bootstrap_ci(scores, pooled_mean_rows, n_resamples=400, seed=2, vectorized=True)
    assert one == pytest.approx(many, abs=1e-12)
