"""Shared validation, seeding and bootstrap helpers for :mod:`adpo_bench.stats`."""

from __future__ import annotations

import hashlib
from collections.abc import Hashable, Sequence
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import rankdata

FloatArray = NDArray[np.float64]
Scores: TypeAlias = Sequence[float] | NDArray[np.floating[Any]]


def as_sample(values: ArrayLike, name: str = "sample") -> FloatArray:
    """Return ``values`` as a non-empty, finite, one-dimensional float array."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {array.shape}")
    if array.size == 0:
        raise ValueError(f"{name} must not be empty")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must contain only finite values")
    return array


def check_confidence(confidence: float, n_resamples: int) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be positive, got {n_resamples}")


def derived_seed(seed: int, key: Hashable) -> int:
    """A 64-bit seed that depends only on ``seed`` and ``repr(key)``, stable across processes."""
    digest = hashlib.sha256(f"{seed}|{key!r}".encode()).digest()
    return int.from_bytes(digest[:8], "big")


def percentile_interval(samples: FloatArray, confidence: float) -> tuple[float, float]:
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(samples, [tail, 1.0 - tail])
    return float(low), float(high)


def poi_rows(x: FloatArray, y: FloatArray) -> FloatArray:
    """Probability of improvement of each row of ``x`` over the matching row of ``y``.

    Uses the Mann–Whitney identity U = (sum of the mid-ranks of x) - n_x (n_x + 1) / 2,
    so ties count one half, and PoI = U / (n_x n_y).
    """
    n_x, n_y = x.shape[-1], y.shape[-1]
    ranks = rankdata(np.concatenate([x, y], axis=-1), axis=-1)
    u_statistic = ranks[..., :n_x].sum(axis=-1) - n_x * (n_x + 1) / 2.0
    return np.asarray(u_statistic / (n_x * n_y), dtype=np.float64)


def bootstrap_poi(x: FloatArray, y: FloatArray, n_resamples: int, rng: np.random.Generator) -> FloatArray:
    """PoI of ``n_resamples`` bootstrap replicates, each arm resampled independently with replacement."""
    x_index = rng.integers(0, x.size, size=(n_resamples, x.size))
    y_index = rng.integers(0, y.size, size=(n_resamples, y.size))
    return poi_rows(x[x_index], y[y_index])
