"""Shared set-up for the algorithm tests: an algorithm on reach, fed transitions by hand, and a
resumed run through the harness that must match an uninterrupted one."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import torch
from torch import Tensor, nn

from adpo_bench import registry
from adpo_bench.algorithms.base import Algorithm, AlgorithmContext, Transition, build_config
from adpo_bench.checkpoints.io import load_checkpoint
from adpo_bench.harness.run_cell import run_cell
from adpo_bench.store.layout import DONE, FAILED, CellDir

from ..helpers import algorithm_suite, failing_update, tiny_cell, without_timing

OptimizerRequest = tuple[str, float, dict[str, Any]]


def make_algorithm(
    cls: type[Algorithm],
    params: dict[str, Any],
    *,
    n_envs: int = 4,
    n_steps: int = 3,
    requests: list[OptimizerRequest] | None = None,
) -> Any:
    """``cls`` with ``params`` on reach's built-in checkpoint; every optimizer is AdamW (weight decay 0
    unless the algorithm's defaults say otherwise), and each request is appended to ``requests``."""
    task = registry.tasks.get("reach")
    assert task.default_checkpoint is not None
    policy, _ = load_checkpoint(registry.checkpoints.get(task.default_checkpoint), task)

    def make(role: str, params: Any, lr: float, **defaults: Any) -> torch.optim.Optimizer:
        if requests is not None:
            requests.append((role, lr, defaults))
        return torch.optim.AdamW(params, lr=lr, **{"weight_decay": 0.0, **defaults})

    ctx = AlgorithmContext(
        task, policy, build_config(cls, params), make, n_envs=n_envs, n_steps=n_steps, n_iterations=2
    )
    return cls(ctx)


def fill(algo: Any, n_steps: int = 2, n_envs: int = 4) -> None:
    """``n_steps`` unrelated vector steps of random observations, none of them ending an episode."""
    for _ in range(n_steps):
        obs = torch.rand(n_envs, 4) * 2 - 1
        actions, _ = algo.act(obs, deterministic=False)
        algo.observe(
            Transition(
                obs,
                actions,
                -torch.rand(n_envs),
                torch.zeros(n_envs, dtype=torch.bool),
                torch.zeros(n_envs, dtype=torch.bool),
                torch.rand(n_envs, 4) * 2 - 1,
            )
        )


def rollout(algo: Any, n_steps: int, n_envs: int = 4) -> None:
    """``n_steps`` vector steps of one episode per env, each successor the next step's observation."""
    obs = torch.rand(n_envs, 4) * 2 - 1
    for t in range(n_steps):
        actions, _ = algo.act(obs, deterministic=False)
        next_obs = torch.rand(n_envs, 4) * 2 - 1
        truncated = torch.full((n_envs,), t == n_steps - 1)
        algo.observe(
            Transition(obs, actions, -torch.rand(n_envs), torch.zeros(n_envs, dtype=torch.bool), truncated, next_obs)
        )
        obs = next_obs


@dataclass
class Call:
    args: tuple[Any, ...]
    kwargs: dict[str, Any]
    result: Any
    grad_enabled: bool  # whether autograd was on, i.e. the call was not under no_grad


def record_calls(monkeypatch: pytest.MonkeyPatch, obj: Any, name: str) -> list[Call]:
    """Wrap ``obj.name`` so that each call still runs and is recorded; returns the record, which fills as calls come."""
    calls: list[Call] = []
    original = getattr(obj, name)

    def recording(*args: Any, **kwargs: Any) -> Any:
        grad_enabled = torch.is_grad_enabled()
        result = original(*args, **kwargs)
        calls.append(Call(args, kwargs, result, grad_enabled))
        return result

    monkeypatch.setattr(obj, name, recording)
    return calls


def snapshot(module: nn.Module) -> list[Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def unchanged(before: list[Tensor], module: nn.Module) -> bool:
    """Whether ``module``'s parameters still equal the ``snapshot`` ``before``."""
    return all(torch.equal(a, b) for a, b in zip(before, module.parameters(), strict=True))


def check_resume_matches(
    tmp_path: Path,
    algorithm: str,
    cls: type[Algorithm],
    params: str,
    arm: str = "adapg",
) -> CellDir:
    """Run 4 iterations straight; run the same cell failing in iteration 3, then resume it from the
    iteration-2 checkpoint: curves and per-iteration rows must match exactly. Returns the reference."""
    text = algorithm_suite(algorithm, params)
    _, reference = tiny_cell(tmp_path / "ref", 4, arm, text=text)
    run_cell(reference)
    assert reference.status() == DONE

    _, resumed = tiny_cell(tmp_path / "resumed", 4, arm, text=text)
    with failing_update(cls, 2), pytest.raises(FloatingPointError):
        run_cell(resumed)
    assert resumed.status() == FAILED and len(resumed.curve()) == 2
    run_cell(resumed)
    assert resumed.status() == DONE
    assert without_timing(resumed.curve()) == without_timing(reference.curve())
    assert without_timing(resumed.iterations()) == without_timing(reference.iterations())
    assert [r["iteration"] for r in reference.curve()] == [0, 2, 4]
    assert all(r["grad_steps"] > 0 for r in reference.iterations())
    return reference
