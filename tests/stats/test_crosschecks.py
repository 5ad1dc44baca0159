"""The project's statistics against independent implementations on the same inputs.

rliable (Agarwal et al., 2021) for the IQM, its stratified bootstrap intervals and the probability of
improvement; statsmodels for the multiple-comparison adjustments; scipy for the rank test. Point
values must agree exactly; bootstrap intervals, drawn from other random streams, within their
Monte-Carlo error.
"""

import numpy as np
import pytest

from adpo_bench.stats import adjusted_p, aggregate_iqm, average_poi, iqm, probability_of_improvement
from adpo_bench.stats.verdict import decision_level

rliable_library = pytest.importorskip("rliable.library")
rliable_metrics = pytest.importorskip("rliable.metrics")
multitest = pytest.importorskip("statsmodels.stats.multitest")

REPS = 20_000
RLIABLE_POI_REPS = 2_000  # rliable runs scipy's rank test per replicate and task: 4 ms each


def scores(seed: int, runs: int = 5, tasks: int = 3, shift: float = 0.0) -> np.ndarray:
    """(runs, tasks), rliable's layout: each task on its own scale, some ties."""
    rng = np.random.default_rng(seed)
    raw = rng.normal(loc=np.arange(tasks), scale=1.0 + np.arange(tasks), size=(runs, tasks)) + shift
    raw[0, 0] = raw[1, 0]
    return raw


def by_task(matrix: np.ndarray) -> dict[str, np.ndarray]:
    return {f"task{t}": matrix[:, t] for t in range(matrix.shape[1])}


def tolerance(*matrices: np.ndarray) -> float:
    """Two percentile bootstraps of REPS replicates: their endpoints differ by well under 1 % of the spread
    (measured: at most 0.3 %)."""
    pooled = np.concatenate([m.ravel() for m in matrices])
    return 0.01 * float(np.ptp(pooled))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_iqm_and_its_stratified_interval_equal_rliables(seed: int) -> None:
    matrix = scores(seed)
    assert iqm(matrix) == pytest.approx(float(rliable_metrics.aggregate_iqm(matrix)), abs=1e-12)
    point, low, high = aggregate_iqm(by_task(matrix), n_resamples=REPS, seed=seed)
    np.random.seed(seed)  # rliable's stratified bootstrap draws from numpy's global generator
    points, intervals = rliable_library.get_interval_estimates(
        {"x": matrix}, lambda m: np.array([rliable_metrics.aggregate_iqm(m)]), reps=REPS
    )
    assert point == pytest.approx(float(points["x"][0]), abs=1e-12)
    assert low == pytest.approx(float(intervals["x"][0, 0]), abs=tolerance(matrix))
    assert high == pytest.approx(float(intervals["x"][1, 0]), abs=tolerance(matrix))


@pytest.mark.parametrize("seed", [0, 1])
def test_probability_of_improvement_and_its_interval_equal_rliables(seed: int) -> None:
    x, y = scores(seed, shift=0.8), scores(seed + 100, runs=4)
    pairs = {f"task{t}": (x[:, t], y[:, t]) for t in range(x.shape[1])}
    ours_per_task = [probability_of_improvement(a, b) for a, b in pairs.values()]
    assert np.mean(ours_per_task) == pytest.approx(float(rliable_metrics.probability_of_improvement(x, y)), abs=1e-12)
    point, low, high = average_poi(pairs, n_resamples=REPS, seed=seed)
    np.random.seed(seed)
    points, intervals = rliable_library.get_interval_estimates(
        {"x,y": [x, y]},
        lambda a, b: np.array([rliable_metrics.probability_of_improvement(a, b)]),
        reps=RLIABLE_POI_REPS,
    )
    assert point == pytest.approx(float(points["x,y"][0]), abs=1e-12)
    grid = 1.0 / (x.shape[0] * y.shape[0] * x.shape[1])  # the average PoI moves in steps of this
    assert low == pytest.approx(float(intervals["x,y"][0, 0]), abs=2 * grid)
    assert high == pytest.approx(float(intervals["x,y"][1, 0]), abs=2 * grid)


@pytest.mark.parametrize("seed", range(5))
def test_adjustments_and_decisions_equal_statsmodels(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p = np.concatenate([rng.uniform(0, 0.02, 4), rng.uniform(0, 1, 8)])
    for ours, theirs in (("fdr", "fdr_bh"), ("fwer", "bonferroni")):
        reject, corrected, _, _ = multitest.multipletests(p, alpha=0.05, method=theirs)
        assert adjusted_p(p, ours) == pytest.approx(corrected, abs=1e-12)  # type: ignore[arg-type]
        assert list(p <= decision_level(p, 0.05, ours)) == list(reject)  # type: ignore[arg-type]
