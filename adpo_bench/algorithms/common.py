"""Pieces several algorithms share: reward scaling, advantage estimation, target networks, the
replay schedule, optimizer steps and per-update metrics."""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor, nn


class RunningRewardScaler:
    """Divides rewards by the running std of a discounted return, clipped to ±``clip``.

    As the reference's ``RunningRewardScaler``, its own discount is 0.99 whatever the task's. Its running
    variance takes in the returns one vector step at a time and divides the summed squares by the count;
    with ``reference`` it takes in a call's whole (T, n_envs) block at once and divides by the count − 1,
    as the reference's ``RunningMeanStd`` does.
    """

    def __init__(
        self,
        n_envs: int,
        gamma: float = 0.99,
        clip: float = 10.0,
        eps: float = 1e-8,
        device: torch.device | None = None,
        reference: bool = False,
    ) -> None:
        self.gamma, self.clip, self.eps, self.reference = gamma, clip, eps, reference
        self.device = device or torch.device("cpu")
        self.ret = torch.zeros(n_envs, dtype=torch.float64, device=self.device)
        self.mean = torch.zeros((), dtype=torch.float64, device=self.device)
        self.var = torch.ones((), dtype=torch.float64, device=self.device)
        self.count = torch.tensor(1e-4, dtype=torch.float64, device=self.device)

    def _update(self, batch: Tensor) -> None:
        b_mean, b_var, b_count = batch.mean(), batch.var(unbiased=False), batch.numel()
        delta = b_mean - self.mean
        total = self.count + b_count
        self.mean = self.mean + delta * b_count / total
        m2 = self.var * self.count + b_var * b_count + delta**2 * self.count * b_count / total
        self.var = m2 / (total - 1 if self.reference else total)
        self.count = total

    def __call__(self, rewards: Tensor, dones: Tensor) -> Tensor:
        """Scale a (T, n_envs) block of rewards; ``dones`` ends each env's running return."""
        block = []
        for t in range(rewards.shape[0]):
            self.ret = self.ret * self.gamma + rewards[t].double()
            if self.reference:
                block.append(self.ret)
            else:
                self._update(self.ret)
            self.ret = self.ret * (~dones[t]).double()
        if block:
            self._update(torch.cat(block))
        scaled = rewards.double() / torch.sqrt(self.var + self.eps)
        return scaled.clamp(-self.clip, self.clip).to(rewards.dtype)

    def state_dict(self) -> dict[str, Any]:
        return {"ret": self.ret, "mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.ret, self.mean, self.var, self.count = (
            state[k].to(self.device) for k in ("ret", "mean", "var", "count")
        )  # checkpoints are read onto the CPU


def gae(
    rewards: Tensor,
    values: Tensor,
    next_values: Tensor,
    terminated: Tensor,
    truncated: Tensor,
    gamma: float,
    lam: float,
) -> Tensor:
    """Generalised advantage estimates over a (T, n_envs) rollout.

    ``next_values[t]`` is V of the true successor of step t, so a truncated episode bootstraps
    from its own final state, a terminated one does not bootstrap, and no estimate runs across
    an episode boundary.
    """
    advantages = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[0])
    not_terminated = (~terminated).to(rewards.dtype)
    continues = (~(terminated | truncated)).to(rewards.dtype)
    for t in range(rewards.shape[0] - 1, -1, -1):
        delta = rewards[t] + gamma * next_values[t] * not_terminated[t] - values[t]
        last = delta + gamma * lam * continues[t] * last
        advantages[t] = last
    return advantages


def reference_next_values(
    values: Tensor, next_values: Tensor, truncated: Tensor, last_continuation: Tensor | None = None
) -> Tensor:
    """Successor values as the reference's GAE reads them over a (T, n_envs) rollout.

    The reference takes V of the observation each env continues from after a step, so a truncated
    step bootstraps from the first state of the next episode (the env resets inside the step)
    rather than from its own final state. For every row but the last that is V of the next row's
    observation; the last row uses ``last_continuation`` (V of what the envs continue from after
    the rollout) where given, else keeps ``next_values``.
    """
    out = next_values.clone()
    out[:-1] = torch.where(truncated[:-1], values[1:], next_values[:-1])
    if last_continuation is not None:
        out[-1] = torch.where(truncated[-1], last_continuation, next_values[-1])
    return out


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target ← (1 − τ)·target + τ·source."""
    torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), tau)


def batched(fn: Any, *tensors: Tensor, batch_size: int) -> Tensor:
    """Apply ``fn`` over leading-dim slices of ``tensors`` and concatenate (bounded memory, no grad)."""
    n = tensors[0].shape[0]
    with torch.no_grad():
        return torch.cat([fn(*(t[i : i + batch_size] for t in tensors)) for i in range(0, n, batch_size)])


def grad_steps_per_iteration(n_steps: int, n_envs: int, batch_size: int, replay_ratio: float) -> int:
    """The reference's ``int(n_steps·n_envs / batch_size · replay_ratio)``, at least 1.

    ``replay_ratio`` may be fractional (e.g. 2.4): the floor tolerates the rounding error of a
    product that is a whole number in exact arithmetic.
    """
    return max(1, math.floor(n_steps * n_envs * replay_ratio / batch_size + 1e-9))


def gradient_step(
    optimizer: torch.optim.Optimizer,
    loss: Tensor,
    module: nn.Module | None = None,
    max_grad_norm: float | None = None,
) -> Tensor:
    """One step of ``optimizer`` on ``loss``; returns the loss, detached.

    With ``max_grad_norm``, ``module``'s gradient is first clipped to that total norm.
    """
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if max_grad_norm is not None:
        if module is None:
            raise ValueError("gradient_step: max_grad_norm needs the module whose gradient it clips")
        torch.nn.utils.clip_grad_norm_(module.parameters(), max_grad_norm)
    optimizer.step()
    return loss.detach()


def mean_metrics(series: dict[str, list[Tensor]]) -> dict[str, float]:
    """The mean of each non-empty series, in order; a series that stayed empty (e.g. actor losses
    during the critic warm-up) leaves its key out."""
    return {key: float(torch.stack(values).mean()) for key, values in series.items() if values}
