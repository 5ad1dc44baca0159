"""Suites: TOML files naming tasks, algorithms, optimizer arms, seeds and budgets.

::

    [suite]
    name = "smoke"
    tasks = ["reach"]
    algorithms = ["dppo"]
    optimizers = ["adamw", "adapg"]      # arm names, keys of [optimizers.*]
    baseline = "adamw"                   # the arm verdicts compare against
    seeds = [0, 1, 2]                    # or a count: seeds = 3

    [budget]                             # n_iterations, n_envs, n_steps, eval_every, n_eval_envs, env_groups
    n_iterations = 20

    [execution]                          # how cells run; not part of a cell's identity
    env_workers = 0                      # 1: each env group steps in a worker process
    workers = 2                          # cells at once when the command line does not say

    [optimizers.adapg]
    optimizer = "adapg"                  # registry name (default: the arm's key)
    roles = ["actor"]                    # roles this arm optimizes; the rest use the baseline arm
    omega = 1.2                          # everything else: the optimizer's hyperparameters

    [algorithms.dppo]                    # overrides of the algorithm's defaults
    actor_lr = 3e-4

    [tasks.reach]
    checkpoint = "reach-medium-bc"

    [[overrides]]                        # applied in order to matching cells
    algorithm = "dppo"                   # any of algorithm / task / optimizer; absent = all
    task = "reach"
    budget.n_iterations = 30
    optimizers.adapg.omega = 1.5

A sweep varies one hyperparameter of one arm; each value becomes an arm of its own, named
``<arm>-<parameter><value>`` (e.g. ``adapg-omega0.6``), compared against the baseline::

    [sweep]
    arm = "adapg"
    parameter = "omega"
    values = [0.6, 0.8, 1.0, 1.2, 1.5]

A candidate arm without ``roles`` optimizes the ``actor`` role only (ADPO adapts the policy's
optimizer; critics keep the baseline's). ``roles = "all"`` makes it replace every optimizer.
"""

from __future__ import annotations

import copy
import importlib.resources
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

BUDGET_DEFAULTS: dict[str, Any] = {
    "n_iterations": 20,
    "n_envs": 16,
    "n_steps": 10,
    "eval_every": 5,
    "n_eval_envs": 32,
    "env_groups": 1,
    "reset_every_iteration": False,
}
EXECUTION_DEFAULTS: dict[str, Any] = {"env_workers": 0, "checkpoint_every": None, "device": "cpu", "workers": 1}
DEFAULT_CANDIDATE_ROLES = ["actor"]
ARM_KEYS = ("optimizer", "roles")


class SuiteError(ValueError):
    """A suite file that cannot be read or does not make sense."""


@dataclass(frozen=True)
class Arm:
    name: str
    optimizer: str
    roles: tuple[str, ...] | None  # None = all roles
    hyperparameters: dict[str, Any]


@dataclass
class Suite:
    name: str
    description: str
    tasks: list[str]
    algorithms: list[str]
    arms: list[str]
    baseline: str
    seeds: list[int]
    budget: dict[str, Any]
    execution: dict[str, Any]
    optimizer_tables: dict[str, dict[str, Any]]
    algorithm_tables: dict[str, dict[str, Any]]
    task_tables: dict[str, dict[str, Any]]
    overrides: list[dict[str, Any]]
    source: str = ""
    raw: dict[str, Any] = field(default_factory=dict)
    sweep: dict[str, Any] | None = None

    def resolved(self, algorithm: str, task: str, arm: str) -> dict[str, Any]:
        """Suite-level settings for one (algorithm, task, arm) after every matching override."""
        out = {
            "budget": dict(self.budget),
            "execution": dict(self.execution),
            "optimizers": copy.deepcopy(self.optimizer_tables),
            "algorithm": dict(self.algorithm_tables.get(algorithm, {})),
            "task": dict(self.task_tables.get(task, {})),
        }
        for ov in self.overrides:
            if not all(
                _matches(ov.get(key), value)
                for key, value in (("algorithm", algorithm), ("task", task), ("optimizer", arm))
            ):
                continue
            out["budget"].update(ov.get("budget", {}))
            out["execution"].update(ov.get("execution", {}))
            for arm_name, table in ov.get("optimizers", {}).items():
                out["optimizers"].setdefault(arm_name, {}).update(table)
            out["algorithm"].update(ov.get("algorithms", {}).get(algorithm, {}))
            out["task"].update(ov.get("tasks", {}).get(task, {}))
        return out

    def arm(self, name: str, tables: dict[str, dict[str, Any]]) -> Arm:
        table = dict(tables.get(name, {}))
        optimizer = table.pop("optimizer", name)
        default_roles: Any = None if name == self.baseline else DEFAULT_CANDIDATE_ROLES
        roles = table.pop("roles", default_roles)
        if roles == "all":
            roles = None
        elif roles is not None and (not isinstance(roles, list) or not all(isinstance(r, str) for r in roles)):
            raise SuiteError(f"suite {self.name!r}: optimizers.{name}.roles must be a list of role names or 'all'")
        return Arm(name, optimizer, tuple(roles) if roles is not None else None, table)


def _matches(pattern: str | list[str] | None, value: str) -> bool:
    return pattern is None or value == pattern or (isinstance(pattern, list) and value in pattern)


def builtin_suites() -> dict[str, Path]:
    folder = importlib.resources.files("adpo_bench") / "suites"
    return {Path(str(p)).stem: Path(str(p)) for p in folder.iterdir() if str(p).endswith(".toml")}


def suite_path(name_or_path: str) -> Path:
    builtin = builtin_suites()
    if name_or_path in builtin:
        return builtin[name_or_path]
    path = Path(name_or_path)
    if path.suffix == ".toml" and path.exists():
        return path
    known = ", ".join(sorted(builtin))
    raise SuiteError(f"unknown suite {name_or_path!r}: not a built-in ({known}) nor an existing .toml file")


def load_suite(name_or_path: str) -> Suite:
    path = suite_path(name_or_path)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SuiteError(f"suite file {path} is not valid TOML: {exc}") from None
    return parse_suite(raw, source=str(path))


def _require(table: dict[str, Any], key: str, kind: type, where: str) -> Any:
    if key not in table:
        raise SuiteError(f"{where}: missing required key {key!r}")
    value = table[key]
    if not isinstance(value, kind):
        raise SuiteError(f"{where}: {key!r} must be a {kind.__name__}, got {type(value).__name__}")
    return value


def _string_list(table: dict[str, Any], key: str, where: str) -> list[str]:
    value = _require(table, key, list, where)
    if not value or not all(isinstance(v, str) for v in value):
        raise SuiteError(f"{where}: {key!r} must be a non-empty list of names")
    return list(value)


def _check_keys(table: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise SuiteError(
            f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(sorted(allowed))}"
        )


def parse_suite(raw: dict[str, Any], source: str = "<memory>") -> Suite:
    where = f"suite {source}"
    _check_keys(raw, {"suite", "budget", "execution", "optimizers", "algorithms", "tasks", "overrides", "sweep"}, where)
    head = raw.get("suite")
    if not isinstance(head, dict):
        raise SuiteError(f"{where}: missing [suite] table")
    _check_keys(
        head, {"name", "description", "tasks", "algorithms", "optimizers", "baseline", "seeds"}, f"{where} [suite]"
    )
    name = _require(head, "name", str, f"{where} [suite]")
    seeds_raw = head.get("seeds", 3)
    if isinstance(seeds_raw, int) and seeds_raw > 0:
        seeds = list(range(seeds_raw))
    elif isinstance(seeds_raw, list) and seeds_raw and all(isinstance(s, int) for s in seeds_raw):
        seeds = list(seeds_raw)
    else:
        raise SuiteError(f"{where} [suite]: 'seeds' must be a positive count or a list of integers")
    arms = _string_list(head, "optimizers", f"{where} [suite]")
    baseline = head.get("baseline", arms[0])
    if baseline not in arms:
        raise SuiteError(f"{where} [suite]: baseline {baseline!r} is not among optimizers {arms}")
    budget = dict(BUDGET_DEFAULTS)
    _check_keys(raw.get("budget", {}), set(BUDGET_DEFAULTS), f"{where} [budget]")
    budget.update(raw.get("budget", {}))
    execution = dict(EXECUTION_DEFAULTS)
    _check_keys(raw.get("execution", {}), set(EXECUTION_DEFAULTS), f"{where} [execution]")
    execution.update(raw.get("execution", {}))
    for key, value in budget.items():
        if isinstance(BUDGET_DEFAULTS[key], bool):
            if not isinstance(value, bool):
                raise SuiteError(f"{where} [budget]: {key!r} must be true or false, got {value!r}")
        elif isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise SuiteError(f"{where} [budget]: {key!r} must be a positive integer, got {value!r}")
    overrides = raw.get("overrides", [])
    if not isinstance(overrides, list):
        raise SuiteError(f"{where}: 'overrides' must be an array of tables ([[overrides]])")
    for i, ov in enumerate(overrides):
        _check_keys(
            ov,
            {"algorithm", "task", "optimizer", "budget", "execution", "optimizers", "algorithms", "tasks"},
            f"{where} overrides[{i}]",
        )
    suite = Suite(
        name=name,
        description=str(head.get("description", "")),
        tasks=_string_list(head, "tasks", f"{where} [suite]"),
        algorithms=_string_list(head, "algorithms", f"{where} [suite]"),
        arms=arms,
        baseline=baseline,
        seeds=seeds,
        budget=budget,
        execution=execution,
        optimizer_tables=dict(raw.get("optimizers", {})),
        algorithm_tables=dict(raw.get("algorithms", {})),
        task_tables=dict(raw.get("tasks", {})),
        overrides=overrides,
        source=source,
        raw=raw,
    )
    if "sweep" in raw:
        _expand_sweep(suite, raw["sweep"], where)
    for arm in suite.arms:
        suite.arm(arm, suite.optimizer_tables)
    return suite


def sweep_arm_name(arm: str, parameter: str, value: Any) -> str:
    return f"{arm}-{parameter}{value:g}" if isinstance(value, float) else f"{arm}-{parameter}{value}"


def _expand_sweep(suite: Suite, sweep: Any, where: str) -> None:
    """Replace the swept arm by one arm per value; record which arm holds which value."""
    if not isinstance(sweep, dict):
        raise SuiteError(f"{where}: [sweep] must be a table")
    _check_keys(sweep, {"arm", "parameter", "values"}, f"{where} [sweep]")
    arm = _require(sweep, "arm", str, f"{where} [sweep]")
    parameter = _require(sweep, "parameter", str, f"{where} [sweep]")
    values = _require(sweep, "values", list, f"{where} [sweep]")
    if arm not in suite.arms or arm == suite.baseline:
        raise SuiteError(f"{where} [sweep]: arm {arm!r} must be one of the non-baseline optimizers {suite.arms}")
    if not values or parameter in ARM_KEYS:
        raise SuiteError(f"{where} [sweep]: needs a hyperparameter name and a non-empty list of values")
    generated = {}
    for value in values:
        name = sweep_arm_name(arm, parameter, value)
        table = dict(suite.optimizer_tables.get(arm, {}))
        table.setdefault("optimizer", arm)
        table[parameter] = value
        suite.optimizer_tables[name] = table
        generated[name] = value
    position = suite.arms.index(arm)
    suite.arms[position : position + 1] = list(generated)
    for ov in suite.overrides:  # what an override says of the swept arm holds for each of its values
        if ov.get("optimizer") == arm:
            ov["optimizer"] = list(generated)
        table = ov.get("optimizers", {}).pop(arm, None)
        if table is not None:
            if parameter in table:
                raise SuiteError(f"{where}: an override sets the swept parameter {parameter!r} of {arm!r}")
            for name in generated:
                ov["optimizers"].setdefault(name, {}).update(table)
    suite.sweep = {"arm": arm, "parameter": parameter, "arms": generated}
