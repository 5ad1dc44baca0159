"""The contract between the harness and a fine-tuning algorithm.

The harness owns the loop, the environments and the optimizers' classes: it builds an
algorithm from an :class:`AlgorithmContext`, and per iteration calls ``act`` and ``observe``
for every vector step of the rollout, then ``update`` once. An algorithm asks for each of its
optimizers by role through ``ctx.make_optimizer(role, params, lr)`` and never names a torch
optimizer class itself, so that in a comparison the optimizer is the only thing that differs.
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import torch
from torch import Tensor, nn

from adpo_bench.policy.diffusion import DiffusionPolicy
from adpo_bench.specs import TaskSpec


class OptimizerFactory(Protocol):
    """``(role, params, lr, **defaults)``: the optimizer the cell's config names for ``role``.

    ``defaults`` are the algorithm's reference hyperparameters for that role (e.g. DIPO's
    eps=1e-5 for its action optimizer); the suite's hyperparameters for the arm override them.
    """

    def __call__(
        self, role: str, params: Iterable[nn.Parameter] | Iterable[Tensor], lr: float, **defaults: Any
    ) -> torch.optim.Optimizer: ...


@dataclass
class AlgorithmContext:
    task: TaskSpec
    policy: DiffusionPolicy
    config: Any
    make_optimizer: OptimizerFactory
    n_envs: int
    n_steps: int
    n_iterations: int
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def gamma(self) -> float:
        override = getattr(self.config, "gamma", None)
        return self.task.gamma if override is None else float(override)


@dataclass
class Transition:
    """One vector step: ``next_obs`` is the true successor (the final observation where an episode ended);
    ``continuation_obs``, where the rollout records it, is what each env continues from (the next
    episode's first observation where an episode ended, else ``next_obs``)."""

    obs: Tensor
    actions: Tensor
    reward: Tensor
    terminated: Tensor
    truncated: Tensor
    next_obs: Tensor
    extras: dict[str, Tensor] = field(default_factory=dict)
    continuation_obs: Tensor | None = None


class Algorithm:
    """Base class: holds the networks and optimizers whose state makes a resumable checkpoint."""

    name: ClassVar[str]
    version: ClassVar[int] = 1
    roles: ClassVar[tuple[str, ...]]
    Config: ClassVar[type]

    def __init__(self, ctx: AlgorithmContext) -> None:
        self.ctx = ctx
        self.config = ctx.config
        self.device = ctx.device
        self.networks: dict[str, nn.Module] = {}
        self.optimizers: dict[str, torch.optim.Optimizer] = {}

    @property
    def acts_on_final_obs(self) -> bool:
        """Whether the rollout hands ``act`` the final observation of an episode truncated in the last
        step, not the next episode's first (the reference's IDQL and QSM, see harness/rollout.py)."""
        return False

    # --- the loop's calls ------------------------------------------------------------------
    def act(self, obs: Tensor, *, deterministic: bool) -> tuple[Tensor, dict[str, Tensor]]:
        raise NotImplementedError

    def observe(self, transition: Transition) -> None:
        raise NotImplementedError

    def update(self, iteration: int) -> dict[str, float]:
        raise NotImplementedError

    # --- optimizers ------------------------------------------------------------------------
    def optimizer(self, role: str, params: Iterable[nn.Parameter], lr: float, **defaults: Any) -> torch.optim.Optimizer:
        """The harness's optimizer for ``role``, kept for checkpoints."""
        opt = self.transient_optimizer(role, params, lr, **defaults)
        self.optimizers[role] = opt
        return opt

    def transient_optimizer(
        self, role: str, params: Iterable[nn.Parameter] | Iterable[Tensor], lr: float, **defaults: Any
    ) -> torch.optim.Optimizer:
        """An optimizer for ``role`` that is not checkpointed (e.g. one per update over a fresh tensor)."""
        if role not in self.roles:
            raise ValueError(f"{self.name}: optimizer role {role!r} is not among its declared roles {self.roles}")
        return self.ctx.make_optimizer(role, params, lr, **defaults)

    # --- checkpoints -----------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "networks": {k: m.state_dict() for k, m in self.networks.items()},
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
            "extra": self.extra_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for k, m in self.networks.items():
            m.load_state_dict(state["networks"][k])
        for k, o in self.optimizers.items():
            o.load_state_dict(state["optimizers"][k])
        self.load_extra_state(state["extra"])

    def extra_state(self) -> dict[str, Any]:
        return {}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        del state


def build_config(algorithm: type[Algorithm], params: dict[str, Any]) -> Any:
    """The algorithm's Config with ``params`` applied; an unknown key is a clear error."""
    fields = {f.name: f for f in dataclasses.fields(algorithm.Config)}
    for key in params:
        if key not in fields:
            close = difflib.get_close_matches(key, fields, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"unknown {algorithm.name} parameter {key!r}{hint}")
    converted = {k: tuple(v) if isinstance(v, list) else v for k, v in params.items()}
    return algorithm.Config(**converted)


IDENTITY_NEUTRAL = "identity_neutral_at_default"


def added_switch(default: bool = False) -> Any:
    """A Config field added after cells were recorded, whose default is the behaviour they ran with.

    A cell's id hashes its parameters (:func:`config_to_dict`), so a plain new field would give every
    recorded cell a new id. A field declared this way is left out of those parameters while it holds
    its default and is part of them once set: adding it keeps every recorded id, and setting it makes
    a new cell. ``build_config`` restores the default of a field left out.
    """
    return field(default=default, metadata={IDENTITY_NEUTRAL: True})


def _left_out(spec: dataclasses.Field[Any], value: Any) -> bool:
    return bool(spec.metadata.get(IDENTITY_NEUTRAL)) and value == spec.default


def config_to_dict(config: Any) -> dict[str, Any]:
    """The parameters that make a cell's identity: every field of ``config``, less the
    :func:`added_switch` fields that hold their default."""
    out = {}
    for spec in dataclasses.fields(config):
        value = getattr(config, spec.name)
        if not _left_out(spec, value):
            out[spec.name] = list(value) if isinstance(value, tuple) else value
    return out
