"""`adpo-bench check`: every registered item passes its contract test, and each check catches what it is for."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from adpo_bench import conformance, registry
from adpo_bench.algorithms.dppo import DPPO
from adpo_bench.cli import main
from adpo_bench.contracts import ContractError
from adpo_bench.registry import RegistryError
from adpo_bench.specs import CheckpointSpec
from adpo_bench.tasks import reach

from .helpers import make_distribution

# building robosuite envs and starting ray take ~10 s each on the 2-core box
SLOW_ITEMS = {("tasks", "lift"), ("tasks", "can"), ("tasks", "square"), ("executors", "ray")}


def _registered() -> list[Any]:
    return [
        pytest.param(kind, name, id=f"{kind}:{name}", marks=[pytest.mark.slow] if (kind, name) in SLOW_ITEMS else [])
        for kind, name in conformance.items()
    ]


@pytest.mark.parametrize("kind,name", _registered())
def test_every_registered_item_passes_its_contract(kind: str, name: str):
    result = conformance.check(kind, name)
    assert result.status in (conformance.OK, conformance.SKIPPED), result.line()
    if result.status == conformance.SKIPPED:  # only for a missing optional dependency, which it names
        assert "install" in result.reason, result.line()


@pytest.fixture
def registered():
    """Register in-process items for one test; they are removed afterwards."""
    added: list[tuple[registry.Registry[Any], str]] = []

    def add(reg: registry.Registry[Any], name: str, obj: Any) -> None:
        reg.register(name, obj)
        added.append((reg, name))

    yield add
    for reg, name in added:
        reg.unregister(name)


def _failed(kind: str, name: str) -> str:
    result = conformance.check(kind, name)
    assert result.status == conformance.FAILED, result.line()
    assert result.line().startswith(f"{conformance.LABELS[kind]} {name} (<in-process>): FAILED: ")
    return result.reason


# --- optimizers ----------------------------------------------------------------------------
class ForgetfulSGD(torch.optim.Optimizer):
    """Momentum kept on the object, not in ``self.state``: its state_dict() cannot carry it."""

    def __init__(self, params: Any, lr: float = 1e-3) -> None:
        super().__init__(params, {"lr": lr})
        self.velocity: dict[int, torch.Tensor] = {}

    @torch.no_grad()
    def step(self, closure: Any = None) -> None:
        for group in self.param_groups:
            for p in group["params"]:
                v = self.velocity.setdefault(id(p), torch.zeros_like(p))
                v.mul_(0.9).add_(p.grad)
                p.sub_(group["lr"] * v)


class FixedLrSGD(torch.optim.Optimizer):
    def __init__(self, params: Any, lr: float = 1e-3) -> None:
        super().__init__(params, {"lr": lr})
        self.fixed = lr

    @torch.no_grad()
    def step(self, closure: Any = None) -> None:
        for group in self.param_groups:
            for p in group["params"]:
                p.sub_(self.fixed * p.grad)


def test_optimizer_check_catches_state_outside_its_state_dict_and_a_fixed_lr(registered):
    registered(registry.optimizers, "forgetful", ForgetfulSGD)
    registered(registry.optimizers, "fixed-lr", FixedLrSGD)
    assert "a twin loaded from its state_dict steps differently" in _failed("optimizers", "forgetful")
    assert "lr set to 0" in _failed("optimizers", "fixed-lr")


def test_optimizer_check_catches_a_factory_that_ignores_the_harness_lr(registered):
    registered(registry.optimizers, "own-lr", lambda params, lr, **kw: torch.optim.SGD(params, lr=0.5))
    assert "param groups hold lr ['0.5']" in _failed("optimizers", "own-lr")


# --- algorithms ----------------------------------------------------------------------------
class CountingDPPO(DPPO):
    """Scales its actor's lr by how many updates it has made, a count its state_dict() forgets."""

    name = "counting-dppo"

    def __init__(self, ctx: Any) -> None:
        super().__init__(ctx)
        self.updates = 0

    def update(self, iteration: int) -> dict[str, float]:
        self.updates += 1
        for group in self.actor_optimizer.param_groups:
            group["lr"] = self.config.actor_lr * self.updates
        return super().update(iteration)


class NumpyStateDPPO(DPPO):
    name = "numpy-state-dppo"

    def extra_state(self) -> dict[str, Any]:
        return {**super().extra_state(), "history": [np.float64(1.0)], "when": object()}


class NotAnAlgorithm:
    name = "nope"
    roles = ("actor",)

    @dataclasses.dataclass
    class Config:
        lr: float = 1e-3


def test_algorithm_check_catches_state_that_does_not_resume_exactly(registered):
    registered(registry.algorithms, "counting-dppo", CountingDPPO)
    reason = _failed("algorithms", "counting-dppo")
    assert "resumed from its state_dict, it acts or updates differently" in reason


def test_algorithm_check_catches_state_that_resume_checkpoints_cannot_load(registered):
    registered(registry.algorithms, "numpy-state-dppo", NumpyStateDPPO)
    assert "does not load with torch.load(weights_only=True)" in _failed("algorithms", "numpy-state-dppo")


def test_registry_refuses_what_cannot_be_an_algorithm():
    with pytest.raises(ContractError, match="must be a subclass of adpo_bench.algorithms.base.Algorithm"):
        registry.algorithms.register("nope", NotAnAlgorithm)
    with pytest.raises(ContractError, match="must be a subclass"):
        registry.algorithms.register("nope", lambda ctx: None)

    class NoRoles(DPPO):
        roles = ()

    with pytest.raises(ContractError, match="roles to a non-empty tuple"):
        registry.algorithms.register("no-roles", NoRoles)

    @dataclasses.dataclass
    class Required:
        beta: float

    class NeedsValue(DPPO):
        Config = Required

    with pytest.raises(ContractError, match=r"Config fields \['beta'\] have no default"):
        registry.algorithms.register("needs-value", NeedsValue)
    assert "nope" not in registry.algorithms


def test_an_entry_point_that_is_no_algorithm_is_refused_at_first_use(plugin_root: Path, capsys):
    make_distribution(
        plugin_root,
        "bad-algo",
        {"adpo_bench.algorithms": {"bad": "bad_algo_plugin:Bad"}},
        module_source="class Bad:\n    name = 'bad'\n",
    )
    registry.algorithms.refresh()
    with pytest.raises(RegistryError, match="'bad' from distribution 'bad-algo' is refused: .*must be a subclass"):
        registry.algorithms.get("bad")
    assert main(["check", "bad"]) == 1
    out = capsys.readouterr().out
    assert "algorithm bad (bad-algo): FAILED: " in out and "must be a subclass" in out
    assert out.strip().endswith("0 ok, 1 failed, 0 skipped")


# --- tasks ---------------------------------------------------------------------------------
class ForgetfulReach(reach.ReachVectorEnv):
    """Restores positions and goals but not its RNG, so the next reset differs."""

    def set_state(self, state: dict[str, Any]) -> None:
        self._pos, self._goal, self._t = state["pos"].copy(), state["goal"].copy(), state["t"].copy()


class EndlessReach(reach.ReachVectorEnv):
    def step(self, actions: Any) -> Any:
        obs, reward, terminated, truncated, info = super().step(actions)
        self._t[:] = 0
        return obs, reward, terminated, np.zeros_like(truncated), info


class WideReach(reach.ReachVectorEnv):
    def _obs(self) -> Any:
        return np.concatenate([super()._obs(), np.zeros((self.num_envs, 1), np.float32)], axis=1)


def _reach_like(name: str, env_cls: type, **changes: Any) -> Any:
    return dataclasses.replace(
        reach.REACH, name=name, make_env=lambda n, seed=None, normalization=None: env_cls(n, seed), **changes
    )


def test_task_check_catches_a_restore_that_forgets_an_episode_that_never_ends_and_wrong_dims(registered):
    registered(registry.tasks, "forgetful", _reach_like("forgetful", ForgetfulReach))
    registered(registry.tasks, "endless", _reach_like("endless", EndlessReach))
    registered(registry.tasks, "wide", _reach_like("wide", WideReach))
    assert "restored with set_state(get_state()) diverges" in _failed("tasks", "forgetful")
    assert "did not end within max_episode_steps=40" in _failed("tasks", "endless")
    assert "expected a float32 array (2, 4)" in _failed("tasks", "wide")


def test_a_task_that_cannot_run_here_is_skipped_with_its_reason(registered):
    registered(registry.tasks, "elsewhere", _reach_like("elsewhere", reach.ReachVectorEnv, unavailable=lambda: "no X"))
    result = conformance.check("tasks", "elsewhere")
    assert result.status == conformance.SKIPPED and result.line() == "task elsewhere (<in-process>): skipped: no X"


def test_registry_refuses_a_task_under_another_name_and_inconsistent_scores():
    with pytest.raises(ContractError, match="its TaskSpec is named 'reach'"):
        registry.tasks.register("reach2", reach.REACH)
    with pytest.raises(ContractError, match="'success_rate' needs has_success"):
        registry.tasks.register(
            "x", dataclasses.replace(reach.REACH, name="x", has_success=False, score_metric="success_rate")
        )
    with pytest.raises(ContractError, match="'normalized_score' needs score_min and score_max"):
        registry.tasks.register("y", dataclasses.replace(reach.REACH, name="y", score_min=None, score_max=None))


# --- checkpoints and executors -------------------------------------------------------------
def test_checkpoint_check_catches_a_replaced_file_and_registry_refuses_a_bad_pin(registered, tmp_path: Path):
    good = registry.checkpoints.get("reach-medium-bc")
    copy = tmp_path / "copy.safetensors"
    copy.write_bytes(good.path.read_bytes())
    registered(registry.checkpoints, "copy", dataclasses.replace(good, name="copy", path=copy))
    assert conformance.check("checkpoints", "copy").status == conformance.OK
    data = bytearray(copy.read_bytes())
    data[-10] ^= 0xFF
    copy.write_bytes(bytes(data))
    assert "does not match the registered" in _failed("checkpoints", "copy")
    with pytest.raises(ContractError, match="sha256 must be 64 lowercase hex digits"):
        registry.checkpoints.register("pin", CheckpointSpec("pin", "reach", copy, "abc", "d", "r"))


class SilentExecutor:
    def __init__(self, workers: int = 1, threads: int | None = None) -> None:
        pass

    def run(self, jobs: list[Any], on_done: Any) -> None:
        del jobs, on_done


def test_executor_check_catches_a_job_never_reported(registered):
    registered(registry.executors, "silent", SilentExecutor)
    assert "on_done was called 0 times for one job" in _failed("executors", "silent")
    with pytest.raises(ContractError, match="has no run"):
        registry.executors.register(
            "runless", type("Runless", (), {"__init__": lambda self, workers=1, threads=None: None})
        )


def test_check_names_kinds_and_unknown_names(capsys):
    assert conformance.items(["adamw", "task:reach"]) == [("optimizers", "adamw"), ("tasks", "reach")]
    assert {k for k, _ in conformance.items(kinds=["optimizers"])} == {"optimizers"}
    with pytest.raises(RegistryError, match="did you mean 'adamw'"):
        conformance.items(["adamx"])
    assert main(["check", "adamx"]) == 2
    assert "adpo-bench: error: nothing registered is named 'adamx'" in capsys.readouterr().err
