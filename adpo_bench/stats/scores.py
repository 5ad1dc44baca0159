"""Scalar summaries of one learning curve (one run of one seed)."""

from __future__ import annotations

import math

import numpy as np

from adpo_bench.stats._common import Scores, as_sample


def final_score(values: Scores, fraction: float = 0.1, minimum: int = 1) -> float:
    """Mean of the last ``fraction`` of the evaluation points of a learning curve.

    The number of points is ``ceil(fraction * len(values))``, raised to ``minimum`` and capped at
    ``len(values)``. ``fraction * n`` is rounded to 9 decimals first, so 0.1 of 30 points is 3.
    """
    curve = as_sample(values, "values")
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must lie in (0, 1], got {fraction}")
    if minimum < 1:
        raise ValueError(f"minimum must be at least 1, got {minimum}")
    count = max(minimum, math.ceil(round(fraction * curve.size, 9)))
    return float(curve[-min(count, curve.size) :].mean())


def auc_score(x: Scores, y: Scores) -> float:
    """Normalised area under a learning curve: trapezoid area / (x[-1] - x[0]), i.e. its mean height.

    ``x`` must be strictly increasing. A single point returns its value.
    """
    steps = as_sample(x, "x")
    heights = as_sample(y, "y")
    if steps.size != heights.size:
        raise ValueError(f"x and y differ in length: {steps.size} != {heights.size}")
    if steps.size == 1:
        return float(heights[0])
    widths = np.diff(steps)
    if np.any(widths <= 0):
        raise ValueError("x must be strictly increasing")
    area = np.sum(widths * (heights[1:] + heights[:-1]) / 2.0)
    return float(area / (steps[-1] - steps[0]))
