"""An example adpo_bench plugin: optimizers registered through the ``adpo_bench.optimizers`` group."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch

from adpo_bench_example.lion import Lion

__all__ = ["Lion", "sgd_nesterov"]


def sgd_nesterov(params: Iterable[Any], lr: float = 1e-3, momentum: float = 0.9, **kwargs: Any) -> torch.optim.SGD:
    """SGD with Nesterov momentum; the harness passes ``lr`` and the suite arm's hyperparameters."""
    return torch.optim.SGD(params, lr=lr, momentum=momentum, nesterov=True, **kwargs)
