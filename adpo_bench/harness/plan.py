"""Expand a suite into cells: one (algorithm, optimizer arm, task, seed) with its resolved config.

A cell's id is the sha256 of the canonical JSON of everything that determines its result, so a
changed hyperparameter, budget or checkpoint makes a new cell instead of reusing an old result.
Planning checks every value of the suite against what will receive it (harness/checks.py) first,
so that a bad suite is refused before any cell exists.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from adpo_bench import registry
from adpo_bench.algorithms.base import build_config, config_to_dict
from adpo_bench.contracts import FIRST_OPTIMIZER_VERSION, optimizer_version
from adpo_bench.fileio import canonical_json
from adpo_bench.harness.checks import (
    check_algorithm_table,
    check_device,
    check_optimizer_builds,
    check_optimizer_table,
)
from adpo_bench.harness.suite import ARM_KEYS, Suite, SuiteError, check_references
from adpo_bench.names import InvalidName, check_name
from adpo_bench.specs import TaskSpec

SCHEMA = 1
TASK_TABLE_KEYS = {"checkpoint"}
# the command-line flag that selects cells by each Cell attribute
SELECT_FLAGS = {"algorithm": "--algorithm", "arm": "--optimizer", "task": "--task", "seed": "--seeds"}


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


def _optimizer_for_roles(
    suite: Suite, settings: dict[str, Any], arm_name: str, roles: Iterable[str], built: set[str]
) -> dict[str, Any]:
    arm = suite.arm(arm_name, settings["optimizers"])
    baseline = suite.arm(suite.baseline, settings["optimizers"])
    roles = tuple(roles)
    if arm.roles is not None:
        unknown = [r for r in arm.roles if r not in roles]
        if unknown:
            raise SuiteError(
                f"{suite.where} [optimizers.{arm_name}]: 'roles' names {unknown}, which the algorithm lacks "
                f"(it has {list(roles)})"
            )
    out = {}
    for role in roles:
        chosen = arm if arm.roles is None or role in arm.roles else baseline
        hyperparameters = dict(sorted(chosen.hyperparameters.items()))
        entry: dict[str, Any] = {"optimizer": chosen.optimizer, "hyperparameters": hyperparameters}
        version = optimizer_version(registry.optimizers.get(chosen.optimizer))
        if version != FIRST_OPTIMIZER_VERSION:  # versions enter ids from 2 on: recorded cells keep theirs
            entry["version"] = version
        key = canonical_json(entry)
        if key not in built:  # each distinct resolved optimizer is built once, over a probe parameter
            where = f"{suite.where} [optimizers.{chosen.name}] with its overrides"
            check_optimizer_builds(chosen.optimizer, registry.optimizers.get(chosen.optimizer), hyperparameters, where)
            built.add(key)
        out[role] = entry
    return out


def _check_checkpoint(suite: Suite, task: str, table: dict[str, Any], where: str) -> None:
    unknown = sorted(set(table) - TASK_TABLE_KEYS)
    if unknown:
        raise SuiteError(f"{where}: unknown key(s) {unknown}; allowed: {', '.join(sorted(TASK_TABLE_KEYS))}")
    if "checkpoint" in table:
        try:
            check_name(table["checkpoint"], "checkpoint name", where)
        except InvalidName as exc:
            raise SuiteError(str(exc)) from None
        spec = registry.checkpoints.get(table["checkpoint"])
        if spec.task != task:
            raise SuiteError(f"{where}: checkpoint {spec.name!r} was trained for task {spec.task!r}, not {task!r}")


def _arm_where(suite: Suite, arm: str) -> str:
    if suite.sweep is not None and arm in suite.sweep["arms"]:
        return f"{suite.where} [sweep] (the arm {arm!r} it makes of [optimizers.{suite.sweep['arm']}])"
    return f"{suite.where} [optimizers.{arm}]"


def check_suite(suite: Suite) -> None:
    """Every table and override of ``suite`` against its algorithm's Config, its optimizer's
    signature and the registered tasks and checkpoints; :class:`SuiteError` naming file, table and key."""
    for algorithm in suite.algorithms:
        registry.algorithms.get(algorithm)
    for task in suite.tasks:
        registry.tasks.get(task)
    check_references(suite)
    check_device(suite.execution["device"], f"{suite.where} [execution]")
    for name in suite.execution.get("loggers", []):
        registry.loggers.get(name)
    for i, ov in enumerate(suite.overrides):
        if "device" in ov.get("execution", {}):
            check_device(ov["execution"]["device"], f"{suite.where} overrides[{i}] execution")
    for algorithm in suite.algorithms:
        config_cls = registry.algorithms.get(algorithm).Config
        check_algorithm_table(
            algorithm, config_cls, suite.algorithm_tables.get(algorithm, {}), f"{suite.where} [algorithms.{algorithm}]"
        )
        for i, ov in enumerate(suite.overrides):
            table = ov.get("algorithms", {}).get(algorithm)
            if table is not None:
                check_algorithm_table(
                    algorithm, config_cls, table, f"{suite.where} overrides[{i}] algorithms.{algorithm}"
                )
    for task in suite.tasks:
        _check_checkpoint(suite, task, suite.task_tables.get(task, {}), f"{suite.where} [tasks.{task}]")
        for i, ov in enumerate(suite.overrides):
            table = ov.get("tasks", {}).get(task)
            if table is not None:
                _check_checkpoint(suite, task, table, f"{suite.where} overrides[{i}] tasks.{task}")
    for arm_name in suite.arms:
        arm = suite.arm(arm_name, suite.optimizer_tables)
        check_optimizer_table(
            arm.optimizer, registry.optimizers.get(arm.optimizer), arm.hyperparameters, _arm_where(suite, arm_name)
        )
        for i, ov in enumerate(suite.overrides):
            table = ov.get("optimizers", {}).get(arm_name)
            if table is None:
                continue
            optimizer = table.get("optimizer", arm.optimizer)
            if not isinstance(optimizer, str):
                raise SuiteError(f"{suite.where} overrides[{i}] optimizers.{arm_name}: 'optimizer' must be a name")
            hyperparameters = {k: v for k, v in table.items() if k not in ARM_KEYS}
            where = f"{suite.where} overrides[{i}] optimizers.{arm_name}"
            check_optimizer_table(optimizer, registry.optimizers.get(optimizer), hyperparameters, where)


def missing_default_checkpoint(suite: Suite, task: TaskSpec) -> str:
    """Why a task whose checkpoint its user makes (e.g. from downloaded data) cannot be planned yet, and how to."""
    from adpo_bench.datasets import MAKERS

    name = task.default_checkpoint
    makers = [maker.name for maker in MAKERS.values() if maker.dataset_id == task.dataset]
    if makers:
        data = f"`adpo-bench data make {makers[0]}`, "
    elif task.dataset:
        data = f"`adpo-bench data fetch {task.dataset}` (needs the network), "
    else:
        data = ""
    return (
        f"{suite.where}: task {task.name!r} needs checkpoint {name!r}, which is not made on this machine: "
        f"{data}then `adpo-bench pretrain {task.name} --register {name}`; or set tasks.{task.name}.checkpoint"
    )


def _cell(suite: Suite, algorithm: str, arm: str, task: str, seed: int, built: set[str]) -> Cell:
    settings = suite.resolved(algorithm, task, arm)
    algo_cls = registry.algorithms.get(algorithm)
    task_spec = registry.tasks.get(task)
    checkpoint_name = settings["task"].get("checkpoint", task_spec.default_checkpoint)
    if checkpoint_name is None:
        raise SuiteError(f"{suite.where}: task {task!r} has no default checkpoint; set tasks.{task}.checkpoint")
    if checkpoint_name == task_spec.default_checkpoint and checkpoint_name not in registry.checkpoints:
        raise SuiteError(missing_default_checkpoint(suite, task_spec))
    checkpoint = registry.checkpoints.get(checkpoint_name)
    if checkpoint.task != task:
        raise SuiteError(f"checkpoint {checkpoint_name!r} was trained for task {checkpoint.task!r}, not {task!r}")
    try:
        params = config_to_dict(build_config(algo_cls, settings["algorithm"]))
    except (TypeError, ValueError) as exc:
        raise SuiteError(f"{suite.where}: {algorithm} on {task}: {exc}") from None
    budget = settings["budget"]
    if budget["n_envs"] % budget["env_groups"]:
        raise SuiteError(
            f"{suite.where}: n_envs {budget['n_envs']} is not divisible by env_groups {budget['env_groups']} "
            f"(for {algorithm}+{arm} on {task})"
        )
    config = {
        "schema": SCHEMA,
        "task": task_spec.describe(),
        "checkpoint": checkpoint.describe(),
        "algorithm": {"name": algorithm, "version": algo_cls.version, "params": params},
        "arm": arm,
        "optimizers": _optimizer_for_roles(suite, settings, arm, algo_cls.roles, built),
        "seed": seed,
        "budget": budget,
    }
    return Cell(suite.name, algorithm, arm, task, seed, config, settings["execution"])


def plan(suite: Suite) -> list[Cell]:
    """Every cell of ``suite`` in a stable order (task, algorithm, arm, seed), after :func:`check_suite`."""
    check_suite(suite)
    built: set[str] = set()
    return [
        _cell(suite, algorithm, arm, task, seed, built)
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
                raise SuiteError(
                    f"{SELECT_FLAGS[key]} {sorted(missing)} is not in this suite (it has {sorted(present)})"
                )
    return [c for c in cells if all(v is None or getattr(c, k) in v for k, v in wanted.items())]
