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

Each step runs, per (device, dtype, step count) bucket of a param group, either torch's foreach ops
or one ``torch.compile``'d kernel that reads θ, g, m, v, h_prev once and writes θ, m, v, h_prev
once: about 1.1–1.4× a fused AdamW step on one CPU thread where foreach takes 3–4×
(benchmarks/bench_optimizers.py). ``fused=False`` (the default) never compiles, so a result does
not depend on whether a machine can build the kernel, and the committed result stores rerun to the
same bytes; ``fused=True`` always compiles; ``fused=None`` compiles buckets of at least
``FUSED_MIN_NUMEL`` elements on CPU and CUDA, where the compile (seconds, once per bucket layout and
process) pays for itself, and falls back to foreach, with one warning, where torch.compile cannot
build the kernel. The two paths agree to float rounding (not bit for bit) and keep the same
state (``step``, ``exp_avg``, ``exp_avg_sq``, ``h_prev`` per
parameter), so a state dict saved from either loads into the other.
"""

from __future__ import annotations

import functools
import math
import types
import warnings
from collections.abc import Callable, Hashable, Iterable
from typing import Any, ClassVar

import torch
from torch import Tensor

OMEGA_RANGE = (0.0, 1.5)
FUSED_MIN_NUMEL = 1 << 18  # the study's 0.55 M actor and 0.28 M double-Q critics; not the small reach networks
FUSED_DEVICES = ("cpu", "cuda")
_compile_failed = False


def _fused_update(
    params: list[Tensor],
    grads: list[Tensor],
    steps: list[Tensor],
    ms: list[Tensor],
    vs: list[Tensor],
    hs: list[Tensor],
    scalars: Tensor,
) -> None:
    """One step of a bucket, per tensor, for torch.compile to fuse; ``scalars`` as ``_step_fused`` packs them."""
    lr, one_minus_beta1, beta2, one_minus_beta2, lam, omega, one_minus_omega, eps, decay, inv_bc1, inv_bc2_sqrt = (
        scalars.unbind()
    )
    for p, g, step, m, v, h_prev in zip(params, grads, steps, ms, vs, hs, strict=True):
        step.add_(1.0)
        m.lerp_(g, one_minus_beta1)
        v.mul_(beta2).addcmul_(g, g, value=one_minus_beta2)
        h = p * decay - lr * g.lerp(m * inv_bc1, lam) / (v.sqrt() * inv_bc2_sqrt + eps)
        p.copy_(omega * h + one_minus_omega * h_prev)
        h_prev.copy_(h)


@functools.cache
def _compiled_update(layout: Hashable) -> Callable[..., None]:
    """``_fused_update`` compiled for one bucket layout. Dynamo allows a code object 8 compiles and
    then raises; each layout gets its own copy of the code, so any number of networks can share a process."""
    update = types.FunctionType(_fused_update.__code__.replace(), _fused_update.__globals__)
    return torch.compile(update, fullgraph=True, dynamic=False, options={"size_asserts": False})


def _layout(params: list[Tensor]) -> Hashable:
    """What tells buckets apart in practice; a bucket differing only in strides recompiles the same copy."""
    return params[0].device, params[0].dtype, tuple(p.shape for p in params)


class ADAPG(torch.optim.Optimizer):
    """The ADAPG optimizer; see the module docstring for the update and its stated assumptions."""

    version: ClassVar[int] = 1  # bump when its arithmetic changes: stored cells of the old one are not reused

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
        *,
        fused: bool | None = False,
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
        self.fused = fused  # an implementation choice, not a hyperparameter: kept out of the state dict
        self._work: dict[Tensor, tuple[Tensor, Tensor]] = {}

    @torch.no_grad()
    def step(self, closure: Callable[[], float] | None = None) -> float | None:  # type: ignore[override]
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            # One bucket per (device, dtype, step count this step); tensors of a group normally share all three.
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
                buckets.setdefault((p.device, p.dtype, int(state["step"].item()) + 1), []).append(p)
            for (device, _, step), params in buckets.items():
                if self._use_fused(device, params):
                    self._step_fused(group, params, step)
                else:
                    self._step_bucket(group, params, step)
        return loss

    def _use_fused(self, device: torch.device, params: list[Tensor]) -> bool:
        if self.fused is not None:
            return self.fused
        return (
            not _compile_failed and device.type in FUSED_DEVICES and sum(p.numel() for p in params) >= FUSED_MIN_NUMEL
        )

    def _step_fused(self, group: dict[str, Any], params: list[Tensor], step: int) -> None:
        global _compile_failed
        lr = float(group["lr"])
        beta1, beta2 = group["betas"]
        omega = group["omega"]
        inv_bc1, inv_bc2_sqrt = 1.0, 1.0
        if group["bias_correction"]:
            inv_bc1, inv_bc2_sqrt = 1.0 / (1.0 - beta1**step), 1.0 / math.sqrt(1.0 - beta2**step)
        scalars = torch.tensor(
            [
                lr,
                1.0 - beta1,
                beta2,
                1.0 - beta2,
                group["lam"],
                omega,
                1.0 - omega,
                group["eps"],
                1.0 - lr * group["weight_decay"],
                inv_bc1,
                inv_bc2_sqrt,
            ],
            dtype=torch.promote_types(params[0].dtype, torch.float32),  # the precision foreach ops use
            device=params[0].device,
        )
        states = [self.state[p] for p in params]
        tensors = (
            params,
            [p.grad for p in params],
            [s["step"] for s in states],
            [s["exp_avg"] for s in states],
            [s["exp_avg_sq"] for s in states],
            [s["h_prev"] for s in states],
        )
        try:
            _compiled_update(_layout(params))(*tensors, scalars)
        except torch._dynamo.exc.BackendCompilerFailed as error:
            if self.fused:
                raise
            _compile_failed = True
            reason = f"{type(error.inner_exception).__name__}: {error.inner_exception}".splitlines()[0]
            warnings.warn(f"ADAPG: torch.compile failed ({reason}); using foreach ops", RuntimeWarning, stacklevel=3)
            self._step_bucket(group, params, step)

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
        for s in states:
            s["step"] += 1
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
