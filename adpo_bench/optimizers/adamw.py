"""The AdamW baseline: torch's AdamW, fused where the device supports it."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch
from torch import Tensor


def adamw(params: Iterable[Tensor] | Iterable[dict[str, Any]], **hyperparameters: Any) -> torch.optim.AdamW:
    """``torch.optim.AdamW`` with ``fused=True`` unless the caller chose ``fused`` or ``foreach``."""
    groups: list[Any] = list(params)
    if "fused" not in hyperparameters and "foreach" not in hyperparameters:
        hyperparameters["fused"] = _fused_supported(groups)
    return torch.optim.AdamW(groups, **hyperparameters)


adamw.version = 1  # type: ignore[attr-defined]  # bump when its arithmetic changes (contracts.optimizer_version)


def _fused_supported(groups: list[Any]) -> bool:
    tensors = [t for p in groups for t in (p["params"] if isinstance(p, dict) else [p])]
    return bool(tensors) and all(
        t.is_floating_point() and t.device.type in ("cpu", "cuda", "mps", "xpu") for t in tensors
    )
