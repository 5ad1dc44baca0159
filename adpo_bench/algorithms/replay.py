"""A circular replay buffer of vector steps, kept as preallocated tensors.

It holds the last ``capacity_steps`` vector steps of ``n_envs`` envs, i.e. up to
``capacity_steps · n_envs`` transitions, in (step, env) layout so that time order survives for
algorithms that need it (DAWR's TD(λ)). ``sample`` draws transitions uniformly; its state
(filled part and write position) goes into checkpoints, through :class:`ReplayAlgorithm` for
the algorithms that keep one.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from adpo_bench.algorithms.base import Algorithm, Transition

FIELDS = ("obs", "actions", "reward", "terminated", "truncated", "next_obs")


class ReplayBuffer:
    def __init__(
        self,
        capacity_steps: int,
        n_envs: int,
        obs_dim: int,
        action_shape: tuple[int, ...],
        device: torch.device | None = None,
        reward_scale: float = 1.0,
    ) -> None:
        if capacity_steps < 1:
            raise ValueError(f"replay capacity must be >= 1 vector step, got {capacity_steps}")
        self.capacity, self.n_envs, self.reward_scale = capacity_steps, n_envs, reward_scale
        device = device or torch.device("cpu")
        shapes: dict[str, tuple[tuple[int, ...], torch.dtype]] = {
            "obs": ((obs_dim,), torch.float32),
            "actions": (tuple(action_shape), torch.float32),
            "reward": ((), torch.float32),
            "terminated": ((), torch.bool),
            "truncated": ((), torch.bool),
            "next_obs": ((obs_dim,), torch.float32),
        }
        self.data = {
            k: torch.zeros((capacity_steps, n_envs, *s), dtype=d, device=device) for k, (s, d) in shapes.items()
        }
        self.position = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size * self.n_envs

    def add(self, transition: Transition, actions: Tensor | None = None) -> None:
        """Store one vector step; ``actions`` replaces the transition's (e.g. clamped) if given."""
        row = self.position
        self.data["obs"][row] = transition.obs
        self.data["actions"][row] = transition.actions if actions is None else actions
        self.data["reward"][row] = transition.reward.float() * self.reward_scale
        self.data["terminated"][row] = transition.terminated
        self.data["truncated"][row] = transition.truncated
        self.data["next_obs"][row] = transition.next_obs
        self.position = (self.position + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample_indices(self, batch_size: int) -> tuple[Tensor, Tensor]:
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        device = self.data["obs"].device
        flat = torch.randint(0, self.size * self.n_envs, (batch_size,), device=device)
        return flat // self.n_envs, flat % self.n_envs

    def sample(self, batch_size: int) -> dict[str, Tensor]:
        steps, envs = self.sample_indices(batch_size)
        return {k: v[steps, envs] for k, v in self.data.items()}

    def gather(self, steps: Tensor, envs: Tensor) -> dict[str, Tensor]:
        return {k: v[steps, envs] for k, v in self.data.items()}

    def write(self, field: str, steps: Tensor, envs: Tensor, values: Tensor) -> None:
        """Overwrite ``field`` of the stored transitions at (``steps``, ``envs``), e.g. DIPO's guided actions."""
        self.data[field][steps, envs] = values

    def ordered(self) -> dict[str, Tensor]:
        """The filled part in time order, each (size, n_envs, …); oldest step first."""
        if self.size < self.capacity:
            return {k: v[: self.size] for k, v in self.data.items()}
        order = torch.cat([torch.arange(self.position, self.capacity), torch.arange(0, self.position)])
        return {k: v[order.to(v.device)] for k, v in self.data.items()}

    def state_dict(self) -> dict[str, Any]:
        """The filled rows as they lie in memory, with the write position: sampling resumes identically.
        The rows are copied out while the buffer is filling: torch.save writes a slice's whole storage."""
        filling = self.size < self.capacity
        rows = {k: v[: self.size].clone() if filling else v for k, v in self.data.items()}
        return {"rows": rows, "size": self.size, "position": self.position}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        size = int(state["size"])
        for key in FIELDS:
            self.data[key][:size] = state["rows"][key].to(self.data[key].device)
        self.size = size
        self.position = int(state["position"])


class ReplayAlgorithm(Algorithm):
    """An algorithm that stores every observed vector step in ``self.buffer``, which its checkpoints carry."""

    buffer: ReplayBuffer

    def observe(self, transition: Transition) -> None:
        self.buffer.add(transition)

    def extra_state(self) -> dict[str, Any]:
        return {"buffer": self.buffer.state_dict()}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        self.buffer.load_state_dict(state["buffer"])
