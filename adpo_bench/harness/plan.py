"""Expand a suite into cells: one (algorithm, optimizer arm, task, seed) with its resolved config.

A cell's id is the sha256 of the canonical JSON of everything that determines its result, so a
changed hyperparameter, budget or checkpoint makes a new cell instead of reusing an old result.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from adpo_bench import registry
from adpo_bench.algorithms.base import build_config, config_to_dict
from adpo_bench.fileio import canonical_json
from adpo_bench.harness.suite import Suite, SuiteError

SCHEMA = 1
TASK_TABLE_KEYS = {"checkpoint"}


@dataclass(frozen=True)
class Cell:
    suite: str
    algorithm: str
    arm: str
    task: str
    seed: int
    config: dict[str, Any]
    execution: dict[str, Any]

    @property
    def cell_id(self) -> str:
        return hashlib.sha256(canonical_json(self.config).encode()).hexdigest()[:16]

    @property
    def relpath(self) -> str:
        return f"{self.task}/{self.algorithm}/{self.arm}/seed{self.seed}-{self.cell_id[:12]}"

    @property
    def label(self) -> str:
        return f"{self.algorithm}+{self.arm} on {self.task}, seed {self.seed}"

    def record(self) -> dict[str, Any]:
        return {
            "cell_id": self.cell_id,
            "suite": self.suite,
            "algorithm": self.algorithm,
            "arm": self.arm,
            "task": self.task,
            "seed": self.seed,
            "config": self.config,
            "execution": self.execution,
        }

    @staticmethod
    def from_record(record: dict[str, Any]) -> Cell:
        return Cell(
            record["suite"],
            record["algorithm"],
            record["arm"],
            record["task"],
            record["seed"],
            record["config"],
            record["execution"],
        )


def _optimizer_for_roles(suite: Suite, settings: dict[str, Any], arm_name: str, roles: Iterable[str]) -> dict[str, Any]:
    arm = suite.arm(arm_name, settings["optimizers"])
    baseline = suite.arm(suite.baseline, settings["optimizers"])
    roles = tuple(roles)
    if arm.roles is not None:
        unknown = [r for r in arm.roles if r not in roles]
        if unknown:
            raise SuiteError(
                f"suite {suite.name!r}: arm {arm_name!r} names role(s) {unknown} the algorithm lacks {roles}"
            )
    out = {}
    for role in roles:
        chosen = arm if arm.roles is None or role in arm.roles else baseline
        registry.optimizers.get(chosen.optimizer)
        out[role] = {"optimizer": chosen.optimizer, "hyperparameters": dict(sorted(chosen.hyperparameters.items()))}
    return out


def _cell(suite: Suite, algorithm: str, arm: str, task: str, seed: int) -> Cell:
    settings = suite.resolved(algorithm, task, arm)
    algo_cls = registry.algorithms.get(algorithm)
    task_spec = registry.tasks.get(task)
    unknown = set(settings["task"]) - TASK_TABLE_KEYS
    if unknown:
        raise SuiteError(f"suite {suite.name!r}: unknown key(s) {sorted(unknown)} in tasks.{task}")
    checkpoint_name = settings["task"].get("checkpoint", task_spec.default_checkpoint)
    if checkpoint_name is None:
        raise SuiteError(f"suite {suite.name!r}: task {task!r} has no default checkpoint; set tasks.{task}.checkpoint")
    checkpoint = registry.checkpoints.get(checkpoint_name)
    if checkpoint.task != task:
        raise SuiteError(f"checkpoint {checkpoint_name!r} was trained for task {checkpoint.task!r}, not {task!r}")
    try:
        params = config_to_dict(build_config(algo_cls, settings["algorithm"]))
    except (TypeError, ValueError) as exc:
        raise SuiteError(f"suite {suite.name!r}: {exc}") from None
    budget = settings["budget"]
    if budget["n_envs"] % budget["env_groups"]:
        raise SuiteError(f"suite {suite.name!r}: n_envs {budget['n_envs']} is not divisible by env_groups")
    config = {
        "schema": SCHEMA,
        "task": task_spec.describe(),
        "checkpoint": checkpoint.describe(),
        "algorithm": {"name": algorithm, "version": algo_cls.version, "params": params},
        "arm": arm,
        "optimizers": _optimizer_for_roles(suite, settings, arm, algo_cls.roles),
        "seed": seed,
        "budget": budget,
    }
    return Cell(suite.name, algorithm, arm, task, seed, config, settings["execution"])


def plan(suite: Suite) -> list[Cell]:
    """Every cell of ``suite`` in a stable order (task, algorithm, arm, seed)."""
    return [
        _cell(suite, algorithm, arm, task, seed)
        for task in suite.tasks
        for algorithm in suite.algorithms
        for arm in suite.arms
        for seed in suite.seeds
    ]


def select(
    cells: list[Cell],
    *,
    algorithms: Iterable[str] | None = None,
    arms: Iterable[str] | None = None,
    tasks: Iterable[str] | None = None,
    seeds: Iterable[int] | None = None,
) -> list[Cell]:
    wanted = {
        "algorithm": set(algorithms) if algorithms else None,
        "arm": set(arms) if arms else None,
        "task": set(tasks) if tasks else None,
        "seed": set(seeds) if seeds else None,
    }
    for key, values in wanted.items():
        if values is not None:
            present = {getattr(c, key) for c in cells}
            missing = values - present
            if missing:
                raise SuiteError(f"--{key} {sorted(missing)} is not in this suite (it has {sorted(present)})")
    return [c for c in cells if all(v is None or getattr(c, k) in v for k, v in wanted.items())]
