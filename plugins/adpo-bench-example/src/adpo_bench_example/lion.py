"""Lion (Chen et al., 2023, "Symbolic Discovery of Optimization Algorithms", Algorithm 2), written from its
update rule, for the optimizer comparison against AdamW and ADAPG.

Per parameter tensor, with m starting at zero:

    c = β₁·m + (1 − β₁)·g
    θ ← θ − lr·(sign(c) + λ·θ)
    m ← β₂·m + (1 − β₂)·g

Every coordinate moves by exactly lr (plus the decoupled weight decay) in the sign of an interpolation
of the gradient and its momentum, so the paper advises a learning rate 3–10× smaller than AdamW's
and a weight decay 3–10× larger. lr is read from the param group at every step, so schedulers work.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import torch
from torch import Tensor


class Lion(torch.optim.Optimizer):
    def __init__(
        self,
        params: Iterable[Tensor] | Iterable[dict[str, Any]],
        lr: float = 1e-4,
        betas: tuple[float, float] = (0.9, 0.99),
        weight_decay: float = 0.0,
    ) -> None:
        if not lr >= 0.0:
            raise ValueError(f"Lion: lr must be >= 0, got {lr}")
        if not all(0.0 <= b < 1.0 for b in betas) or len(betas) != 2:
            raise ValueError(f"Lion: betas must be two numbers in [0, 1), got {betas}")
        if not weight_decay >= 0.0:
            raise ValueError(f"Lion: weight_decay must be >= 0, got {weight_decay}")
        super().__init__(params, {"lr": lr, "betas": tuple(betas), "weight_decay": weight_decay})

    @torch.no_grad()
    def step(self, closure: Callable[[], float] | None = None) -> float | None:  # type: ignore[override]
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            lr, (beta1, beta2), weight_decay = group["lr"], group["betas"], group["weight_decay"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                if p.grad.is_sparse:
                    raise RuntimeError("Lion does not support sparse gradients")
                state = self.state[p]
                if not state:
                    state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                m = state["exp_avg"]
                direction = torch.lerp(p.grad, m, beta1).sign_()  # β₁·m + (1 − β₁)·g, then its sign
                if weight_decay:
                    p.mul_(1.0 - lr * weight_decay)
                p.add_(direction, alpha=-lr)
                m.lerp_(p.grad, 1.0 - beta2)  # β₂·m + (1 − β₂)·g
        return loss
