"""Suite-level summaries across tasks, with stratified bootstrap intervals."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import ArrayLike
from scipy.stats import trim_mean

from adpo_bench.stats._common import (
    FloatArray,
    Scores,
    as_sample,
    bootstrap_poi,
    check_confidence,
    derived_seed,
    percentile_interval,
)
from adpo_bench.stats.verdict import probability_of_improvement


def iqm(scores: ArrayLike) -> float:
    """Interquartile mean of all values (flattened): the mean after trimming 25% from each end."""
    flat = np.asarray(scores, dtype=np.float64).ravel()
    if flat.size == 0:
        raise ValueError("scores must not be empty")
    return float(trim_mean(flat, 0.25))


def _task_samples(scores_by_task: Mapping[str, Scores]) -> dict[str, FloatArray]:
    if not scores_by_task:
        raise ValueError("at least one task is required")
    return {task: as_sample(values, f"scores of {task!r}") for task, values in scores_by_task.items()}


def _task_rng(seed: int, task: str) -> np.random.Generator:
    return np.random.default_rng(derived_seed(seed, task))


def stratified_bootstrap_ci(
    scores_by_task: Mapping[str, Scores],
    statistic: Callable[[Mapping[str, np.ndarray]], float | np.ndarray],
    *,
    confidence: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
    vectorized: bool = False,
) -> tuple[float, float]:
    """Percentile interval of ``statistic`` with runs resampled with replacement within each task.

    Each task draws from its own generator, seeded from ``seed`` and the task name, so the resamples
    of a task do not depend on the other tasks or on the mapping order. With ``vectorized`` the
    statistic gets every resample at once, ``(n_resamples, runs)`` per task, and returns
    ``(n_resamples,)``; the resamples, and so the interval, are the same either way.
    """
    check_confidence(confidence, n_resamples)
    samples = _task_samples(scores_by_task)
    indices = {
        task: _task_rng(seed, task).integers(0, values.size, size=(n_resamples, values.size))
        for task, values in samples.items()
    }
    if vectorized:
        replicates = np.asarray(statistic({task: values[indices[task]] for task, values in samples.items()}))
        return percentile_interval(replicates.astype(np.float64), confidence)
    replicates = np.array(
        [
            statistic({task: values[indices[task][row]] for task, values in samples.items()})
            for row in range(n_resamples)
        ],
        dtype=np.float64,
    )
    return percentile_interval(replicates, confidence)


def _pooled_iqm(scores_by_task: Mapping[str, np.ndarray]) -> float:
    return iqm(np.concatenate(list(scores_by_task.values())))


def aggregate_iqm(
    scores_by_task: Mapping[str, Scores],
    *,
    confidence: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``(point, ci_low, ci_high)`` of the IQM over all runs of all tasks, stratified bootstrap CI."""
    samples = _task_samples(scores_by_task)
    low, high = stratified_bootstrap_ci(
        samples, _pooled_iqm_rows, confidence=confidence, n_resamples=n_resamples, seed=seed, vectorized=True
    )
    return _pooled_iqm(samples), low, high


def _pooled_iqm_rows(resamples: Mapping[str, np.ndarray]) -> np.ndarray:
    return np.asarray(trim_mean(np.concatenate(list(resamples.values()), axis=1), 0.25, axis=1))


def average_poi(
    pairs_by_task: Mapping[str, tuple[Scores, Scores]],
    *,
    confidence: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``(point, ci_low, ci_high)`` of the mean over tasks of the per-task PoI of candidate over baseline.

    The interval is a stratified percentile bootstrap: within every task, each arm's runs are resampled
    independently with replacement (task generators seeded as in :func:`stratified_bootstrap_ci`).
    """
    check_confidence(confidence, n_resamples)
    if not pairs_by_task:
        raise ValueError("at least one task is required")
    arms = {
        task: (as_sample(candidate, f"candidate of {task!r}"), as_sample(baseline, f"baseline of {task!r}"))
        for task, (candidate, baseline) in pairs_by_task.items()
    }
    point = float(np.mean([probability_of_improvement(x, y) for x, y in arms.values()]))
    replicates = np.mean(
        [bootstrap_poi(x, y, n_resamples, _task_rng(seed, task)) for task, (x, y) in arms.items()],
        axis=0,
    )
    low, high = percentile_interval(replicates, confidence)
    return point, low, high
