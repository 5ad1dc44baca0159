"""ADAPG, the adaptive optimizer of the ADPO study (Jiang & Yang, Eq. 25).

Per parameter tensor, with m and v starting at zero and h_prev at the parameters' value at the
first step::

    m = b1·m + (1 − b1)·g
    v = b2·v + (1 − b2)·g²
    h = θ − lr·((1 − lam)·g + lam·m) / (√v + eps)
    θ ← omega·h + (1 − omega)·h_prev
    h_prev ← h

Stated assumptions (the study's formula leaves these open):

* ``lam`` defaults to 0.9. The study calls λ a discount that takes a weighted average of RMSProp
  (λ = 0) and Adam (λ = 1) directions but never gives its value; 0.9 weights momentum as
  heavily as β₁ does while keeping a gradient term, so the method is neither limit.
* ``omega`` defaults to 1.0 (no extrapolation); the study tunes it per task in (0, 1.5].
* ``eps`` defaults to 1e-11, the study's value.
* No bias correction by default (Eq. 25 has none); ``bias_correction=True`` divides m and v by
  (1 − b1ᵗ) and (1 − b2ᵗ) as Adam does.
* ``weight_decay`` defaults to 0 (Eq. 25 has none). When set it is decoupled, as in AdamW:
  θ is multiplied by (1 − lr·weight_decay) before the h-step.
* h_prev starts at θ₀, so the first step is θ₁ = θ₀ + omega·(h₁ − θ₀).

``lr`` is read from the param group at every step, so learning-rate schedulers work.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

import torch
from torch import Tensor

OMEGA_RANGE = (0.0, 1.5)


class ADAPG(torch.optim.Optimizer):
    """The ADAPG optimizer; see the module docstring for the update and its stated assumptions."""

    def __init__(
        self,
        params: Iterable[Tensor] | Iterable[dict[str, Any]],
        lr: float = 1e-4,
        betas: tuple[float, float] = (0.9, 0.999),
        lam: float = 0.9,
        omega: float = 1.0,
        eps: float = 1e-11,
        weight_decay: float = 0.0,
        bias_correction: bool = False,
    ) -> None:
        if not lr >= 0.0:
            raise ValueError(f"ADAPG: lr must be >= 0, got {lr}")
        if not (0.0 <= betas[0] < 1.0 and 0.0 <= betas[1] < 1.0):
            raise ValueError(f"ADAPG: betas must lie in [0, 1), got {betas}")
        if not 0.0 <= lam <= 1.0:
            raise ValueError(f"ADAPG: lam must lie in [0, 1], got {lam}")
        if not OMEGA_RANGE[0] < omega <= OMEGA_RANGE[1]:
            raise ValueError(f"ADAPG: omega must lie in (0, 1.5] as in the study, got {omega}")
        if not eps > 0.0:
            raise ValueError(f"ADAPG: eps must be > 0, got {eps}")
        if not weight_decay >= 0.0:
            raise ValueError(f"ADAPG: weight_decay must be >= 0, got {weight_decay}")
        defaults = dict(
            lr=lr,
            betas=tuple(betas),
            lam=lam,
            omega=omega,
            eps=eps,
            weight_decay=weight_decay,
            bias_correction=bias_correction,
        )
        super().__init__(params, defaults)
        self._work: dict[Tensor, tuple[Tensor, Tensor]] = {}

    @torch.no_grad()
    def step(self, closure: Callable[[], float] | None = None) -> float | None:  # type: ignore[override]
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            # One foreach call per (device, dtype, step count); tensors of a group normally share all three.
            buckets: dict[tuple[torch.device, torch.dtype, int], list[Tensor]] = {}
            for p in group["params"]:
                if p.grad is None:
                    continue
                if p.grad.is_sparse:
                    raise RuntimeError("ADAPG does not support sparse gradients")
                state = self.state[p]
                if not state:
                    state["step"] = torch.tensor(0.0)
                    state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                    state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                    state["h_prev"] = p.detach().clone(memory_format=torch.preserve_format)
                state["step"] += 1
                buckets.setdefault((p.device, p.dtype, int(state["step"])), []).append(p)
            for (_, _, step), params in buckets.items():
                self._step_bucket(group, params, step)
        return loss

    def _scratch(self, params: list[Tensor]) -> tuple[list[Tensor], list[Tensor]]:
        """Two work tensors per parameter, kept between steps: fresh allocations cost more than the math."""
        out_a, out_b = [], []
        for p in params:
            pair = self._work.get(p)
            if pair is None or pair[0].shape != p.shape:
                pair = (torch.empty_like(p), torch.empty_like(p))
                self._work[p] = pair
            out_a.append(pair[0])
            out_b.append(pair[1])
        return out_a, out_b

    def _step_bucket(self, group: dict[str, Any], params: list[Tensor], step: int) -> None:
        lr = float(group["lr"])
        beta1, beta2 = group["betas"]
        lam, omega, eps = group["lam"], group["omega"], group["eps"]
        weight_decay = group["weight_decay"]
        grads = [p.grad for p in params if p.grad is not None]
        states = [self.state[p] for p in params]
        ms = [s["exp_avg"] for s in states]
        vs = [s["exp_avg_sq"] for s in states]
        hs = [s["h_prev"] for s in states]
        direction, denom = self._scratch(params)

        torch._foreach_lerp_(ms, grads, 1.0 - beta1)
        torch._foreach_mul_(vs, beta2)
        torch._foreach_addcmul_(vs, grads, grads, value=1.0 - beta2)

        torch._foreach_copy_(denom, vs)
        torch._foreach_sqrt_(denom)
        torch._foreach_copy_(direction, grads)
        if group["bias_correction"]:
            torch._foreach_div_(denom, math.sqrt(1.0 - beta2**step))
            torch._foreach_lerp_(direction, torch._foreach_div(ms, 1.0 - beta1**step), lam)
        else:
            torch._foreach_lerp_(direction, ms, lam)  # (1 − lam)·g + lam·m
        torch._foreach_add_(denom, eps)

        # θ becomes h = θ·(1 − lr·wd) − lr·direction/(√v + eps), in place.
        if weight_decay != 0.0:
            torch._foreach_mul_(params, 1.0 - lr * weight_decay)
        torch._foreach_addcdiv_(params, direction, denom, value=-lr)
        if omega == 1.0:
            torch._foreach_copy_(hs, params)
            return
        # θ ← omega·h + (1 − omega)·h_prev and h_prev ← h: keep h in the work tensor, then swap the two.
        torch._foreach_copy_(direction, params)
        torch._foreach_lerp_(params, hs, 1.0 - omega)
        for p, state, h in zip(params, states, direction, strict=True):
            self._work[p] = (state["h_prev"], self._work[p][1])
            state["h_prev"] = h
