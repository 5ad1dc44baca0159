"""Suites: TOML files naming tasks, algorithms, optimizer arms, seeds and budgets.

::

    [suite]
    name = "smoke"
    description = "what it compares"     # shown by `adpo-bench list suites`
    expected_time = "9 min, 2 workers"   # how long it took where it was measured, said with the machine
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
    select_seeds = 5                     # optional: seeds 0-4 choose the best value, the rest test it

Verdicts: each candidate arm's table of (task, algorithm) cells is one family of hypotheses::

    [verdicts]
    control = "fdr"                      # "fdr" (Benjamini-Hochberg) or "fwer" (Bonferroni)
    alpha = 0.05

A candidate arm without ``roles`` optimizes the ``actor`` role only (ADPO adapts the policy's
optimizer; critics keep the baseline's). ``roles = "all"`` makes it replace every optimizer.

Reading a suite checks what needs no registry: every name (suite, tasks, algorithms, arms, also the
generated sweep arms) against the one pattern of :mod:`adpo_bench.names`, seeds, budget and
execution values, and that every table and override names something the suite has. Planning it
(:func:`adpo_bench.harness.plan.plan`) checks the rest before any cell exists: algorithm
parameters against their Config's types, optimizer hyperparameters against the optimizer's
signature, checkpoints.
"""

from __future__ import annotations

import copy
import difflib
import importlib.resources
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from adpo_bench.names import LEADERBOARDS_DIR, InvalidName, check_name, is_valid_name

BUDGET_DEFAULTS: dict[str, Any] = {
    "n_iterations": 20,
    "n_envs": 16,
    "n_steps": 10,
    "eval_every": 5,
    "n_eval_envs": 32,
    "env_groups": 1,
    "reset_every_iteration": False,
}
# Budget keys added after cells were recorded, with the default those cells ran with. As an
# algorithm's ``added_switch`` fields (adpo_bench/algorithms/base.py), each is left out of a cell's
# budget while it holds its default, so adding it changed no recorded cell's id; read them with
# :func:`budget_value`.
ADDED_BUDGET_DEFAULTS: dict[str, Any] = {
    # True: a time limit ends an episode as terminal where the reference's env stack reports it so
    # (TaskSpec.reference_time_limit_terminal: gym 0.22's TimeLimit on the locomotion tasks)
    "reference_time_limits": False,
}
# The largest value of each count of a budget: beyond it a cell would not end (or not fit in memory).
BUDGET_MAXIMA: dict[str, int] = {
    "n_iterations": 10**6,
    "n_envs": 10**4,
    "n_steps": 10**5,
    "eval_every": 10**6,
    "n_eval_envs": 10**4,
    "env_groups": 10**4,
}
# what a verdict table controls over its cells (the stats layer's Control), and at which level
VERDICT_CONTROLS = ("fdr", "fwer")
VERDICT_DEFAULTS: dict[str, Any] = {"control": "fdr", "alpha": 0.05}
EXECUTION_DEFAULTS: dict[str, Any] = {
    "env_workers": 0,
    "checkpoint_every": None,
    "device": "cpu",
    "workers": 1,
    "cpus_per_cell": None,  # CPUs the ray and slurm executors reserve per cell (default: its torch threads)
    "gpus_per_cell": 0.0,  # GPUs per cell; ray shares one among cells at a fraction, slurm takes whole ones
    "loggers": [],  # names in the adpo_bench.loggers group (tensorboard, wandb, ...); `run --logger` adds more
}
GPUS_PER_CELL_MAX = 64
DEFAULT_CANDIDATE_ROLES = ["actor"]
ARM_KEYS = ("optimizer", "roles")
OVERRIDE_MATCHERS = {"algorithm": "algorithms", "task": "tasks", "optimizer": "arms"}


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
    expected_time: str = ""  # free text: how long the whole suite takes, on what machine
    sweep: dict[str, Any] | None = None
    verdicts: dict[str, Any] = field(default_factory=lambda: dict(VERDICT_DEFAULTS))

    @property
    def where(self) -> str:
        """How errors name this suite: its file."""
        return f"suite {self.source or self.name}"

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
        out["budget"] = {k: v for k, v in out["budget"].items() if not _added_at_default(k, v)}
        return out

    def arm(self, name: str, tables: dict[str, dict[str, Any]]) -> Arm:
        table = dict(tables.get(name, {}))
        optimizer = table.pop("optimizer", name)
        default_roles: Any = None if name == self.baseline else DEFAULT_CANDIDATE_ROLES
        roles = table.pop("roles", default_roles)
        if roles == "all":
            roles = None
        elif roles is not None and (not isinstance(roles, list) or not all(isinstance(r, str) for r in roles)):
            raise SuiteError(f"{self.where} [optimizers.{name}]: 'roles' must be a list of role names or 'all'")
        if not isinstance(optimizer, str):
            raise SuiteError(
                f"{self.where} [optimizers.{name}]: 'optimizer' must be a registry name, got {optimizer!r}"
            )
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
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SuiteError(f"suite file {path} is not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise SuiteError(f"suite file {path} is not UTF-8 text (byte {exc.start}); TOML files are UTF-8") from None
    return parse_suite(raw, source=str(path))


def _require(table: dict[str, Any], key: str, kind: type, where: str) -> Any:
    if key not in table:
        raise SuiteError(f"{where}: missing required key {key!r}")
    value = table[key]
    if not isinstance(value, kind):
        raise SuiteError(f"{where}: {key!r} must be a {kind.__name__}, got {type(value).__name__}")
    return value


def _name(value: Any, what: str, where: str) -> str:
    try:
        return check_name(value, what, where)
    except InvalidName as exc:
        raise SuiteError(str(exc)) from None


def _string_list(table: dict[str, Any], key: str, where: str) -> list[str]:
    value = _require(table, key, list, where)
    if not value or not all(isinstance(v, str) for v in value):
        raise SuiteError(f"{where}: {key!r} must be a non-empty list of names")
    duplicates = sorted({v for v in value if value.count(v) > 1})
    if duplicates:
        raise SuiteError(f"{where}: {key!r} names {', '.join(map(repr, duplicates))} more than once")
    what = {"tasks": "task name", "algorithms": "algorithm name", "optimizers": "optimizer arm name"}.get(key, "name")
    for v in value:
        _name(v, what, where)
    return list(value)


def _known(name: str, known: list[str], what: str, where: str) -> None:
    if name not in known:
        close = difflib.get_close_matches(name, known, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise SuiteError(f"{where}: {name!r} is not one of the suite's {what} ({', '.join(known)}){hint}")


def _table(raw: Any, where: str) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise SuiteError(f"{where}: must be a table, got {raw!r}")
    return dict(raw)


def _tables(raw: Any, where: str) -> dict[str, dict[str, Any]]:
    if not isinstance(raw, dict) or not all(isinstance(v, dict) for v in raw.values()):
        raise SuiteError(f"{where}: must hold one table per name")
    return dict(raw)


def _seeds(value: Any, where: str) -> list[int]:
    if isinstance(value, int) and not isinstance(value, bool) and value > 0:
        return list(range(value))
    if (
        isinstance(value, list)
        and value
        and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value)
        and len(set(value)) == len(value)
    ):
        return list(value)
    raise SuiteError(
        f"{where}: 'seeds' must be a positive count or a list of distinct non-negative integers, got {value!r}"
    )


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def _check_execution(execution: dict[str, Any], where: str) -> None:
    _check_keys(execution, set(EXECUTION_DEFAULTS), where)
    for key, value in execution.items():
        if key == "loggers" and (not isinstance(value, list) or not all(is_valid_name(n) for n in value)):
            raise SuiteError(f"{where}: 'loggers' must be a list of logger names, got {value!r}")
        if key == "device" and not isinstance(value, str):
            raise SuiteError(f"{where}: 'device' must be a torch device name, got {value!r}")
        if key == "env_workers" and (isinstance(value, bool) or value not in (0, 1)):
            raise SuiteError(f"{where}: 'env_workers' must be 0 (envs in the cell's process) or 1, got {value!r}")
        if key == "gpus_per_cell" and (
            isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value <= GPUS_PER_CELL_MAX
        ):
            most = GPUS_PER_CELL_MAX
            raise SuiteError(f"{where}: 'gpus_per_cell' must be a number >= 0 and <= {most}, got {value!r}")
        if key in ("workers", "checkpoint_every", "cpus_per_cell") and not (
            _positive_int(value) or (value is None and key != "workers")
        ):
            raise SuiteError(f"{where}: {key!r} must be a positive integer, got {value!r}")


def _added_at_default(key: str, value: Any) -> bool:
    return key in ADDED_BUDGET_DEFAULTS and value == ADDED_BUDGET_DEFAULTS[key]


def budget_value(budget: dict[str, Any], key: str) -> Any:
    """``budget[key]``, or the default of an added key that a cell's budget leaves out."""
    return budget[key] if key in budget else ADDED_BUDGET_DEFAULTS[key]


def _check_budget(budget: dict[str, Any], where: str) -> None:
    defaults = BUDGET_DEFAULTS | ADDED_BUDGET_DEFAULTS
    _check_keys(budget, set(defaults), where)
    for key, value in budget.items():
        if isinstance(defaults[key], bool):
            if not isinstance(value, bool):
                raise SuiteError(f"{where}: {key!r} must be true or false, got {value!r}")
        elif not _positive_int(value) or value > BUDGET_MAXIMA[key]:
            raise SuiteError(f"{where}: {key!r} must be a positive integer up to {BUDGET_MAXIMA[key]:,}, got {value!r}")


def _check_keys(table: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise SuiteError(
            f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(sorted(allowed))}"
        )


def parse_suite(raw: dict[str, Any], source: str = "<memory>") -> Suite:
    where = f"suite {source}"
    _check_keys(
        raw,
        {"suite", "budget", "execution", "optimizers", "algorithms", "tasks", "overrides", "sweep", "verdicts"},
        where,
    )
    head = raw.get("suite")
    if not isinstance(head, dict):
        raise SuiteError(f"{where}: missing [suite] table")
    _check_keys(
        head,
        {"name", "description", "expected_time", "tasks", "algorithms", "optimizers", "baseline", "seeds"},
        f"{where} [suite]",
    )
    for key in ("description", "expected_time"):
        if not isinstance(head.get(key, ""), str):
            raise SuiteError(f"{where} [suite]: {key!r} must be a string, got {head[key]!r}")
    name = _name(_require(head, "name", str, f"{where} [suite]"), "suite name", f"{where} [suite]")
    if name == LEADERBOARDS_DIR:
        raise SuiteError(f"{where} [suite]: the name {name!r} is kept for a result store's leaderboards folder")
    seeds = _seeds(head.get("seeds", 3), f"{where} [suite]")
    arms = _string_list(head, "optimizers", f"{where} [suite]")
    baseline = head.get("baseline", arms[0])
    if baseline not in arms:
        raise SuiteError(f"{where} [suite]: baseline {baseline!r} is not among optimizers {arms}")
    budget = dict(BUDGET_DEFAULTS)
    budget.update(_table(raw.get("budget", {}), f"{where} [budget]"))
    _check_budget(budget, f"{where} [budget]")
    execution = dict(EXECUTION_DEFAULTS)
    execution.update(_table(raw.get("execution", {}), f"{where} [execution]"))
    _check_execution(execution, f"{where} [execution]")
    overrides = raw.get("overrides", [])
    if not isinstance(overrides, list):
        raise SuiteError(f"{where}: 'overrides' must be an array of tables ([[overrides]])")
    suite = Suite(
        name=name,
        description=head.get("description", ""),
        expected_time=head.get("expected_time", ""),
        tasks=_string_list(head, "tasks", f"{where} [suite]"),
        algorithms=_string_list(head, "algorithms", f"{where} [suite]"),
        arms=arms,
        baseline=baseline,
        seeds=seeds,
        budget=budget,
        execution=execution,
        optimizer_tables=_tables(raw.get("optimizers", {}), f"{where} [optimizers]"),
        algorithm_tables=_tables(raw.get("algorithms", {}), f"{where} [algorithms]"),
        task_tables=_tables(raw.get("tasks", {}), f"{where} [tasks]"),
        overrides=overrides,
        source=source,
        raw=raw,
        verdicts=_verdicts(raw.get("verdicts", {}), f"{where} [verdicts]"),
    )
    for i, ov in enumerate(overrides):
        _check_override(ov, f"{where} overrides[{i}]")
    if "sweep" in raw:
        _expand_sweep(suite, raw["sweep"], where)
    for arm in suite.arms:
        suite.arm(arm, suite.optimizer_tables)
    return suite


def _verdicts(table: Any, where: str) -> dict[str, Any]:
    """How the suite's verdict tables decide: the error controlled over each table, and its level."""
    out = dict(VERDICT_DEFAULTS)
    out.update(_table(table, where))
    _check_keys(out, set(VERDICT_DEFAULTS), where)
    if out["control"] not in VERDICT_CONTROLS:
        raise SuiteError(f"{where}: 'control' must be one of {', '.join(VERDICT_CONTROLS)}, got {out['control']!r}")
    alpha = out["alpha"]
    if isinstance(alpha, bool) or not isinstance(alpha, float | int) or not 0.0 < alpha < 1.0:
        raise SuiteError(f"{where}: 'alpha' must be a number in (0, 1), got {alpha!r}")
    out["alpha"] = float(alpha)
    return out


def _check_override(ov: Any, where: str) -> None:
    if not isinstance(ov, dict):
        raise SuiteError(f"{where}: must be a table")
    _check_keys(
        ov, {"algorithm", "task", "optimizer", "budget", "execution", "optimizers", "algorithms", "tasks"}, where
    )
    for key in OVERRIDE_MATCHERS:
        pattern = ov.get(key)
        names = pattern if isinstance(pattern, list) else [pattern]
        if pattern is not None and (not names or not all(isinstance(n, str) for n in names)):
            raise SuiteError(f"{where}: {key!r} must be a name or a list of names")
    for section in ("optimizers", "algorithms", "tasks"):
        _tables(ov.get(section, {}), f"{where} {section}")
    _check_budget(_table(ov.get("budget", {}), f"{where} budget"), f"{where} budget")
    _check_execution(_table(ov.get("execution", {}), f"{where} execution"), f"{where} execution")


def check_references(suite: Suite) -> None:
    """Every table and override names a task, algorithm or arm of the suite (a misspelt one would
    silently apply to nothing)."""
    swept = [suite.sweep["arm"]] if suite.sweep is not None else []
    for section, tables, known in (
        ("optimizers", suite.optimizer_tables, suite.arms + swept),
        ("algorithms", suite.algorithm_tables, suite.algorithms),
        ("tasks", suite.task_tables, suite.tasks),
    ):
        for table_name in tables:
            _known(table_name, known, section, f"{suite.where} [{section}.{table_name}]")
    for i, ov in enumerate(suite.overrides):
        where = f"{suite.where} overrides[{i}]"
        for key, attribute in OVERRIDE_MATCHERS.items():
            pattern = ov.get(key)
            for n in [] if pattern is None else pattern if isinstance(pattern, list) else [pattern]:
                _known(n, getattr(suite, attribute), f"{key}s", f"{where} {key}")
        for section, known in (("optimizers", suite.arms), ("algorithms", suite.algorithms), ("tasks", suite.tasks)):
            for table_name in ov.get(section, {}):
                _known(table_name, known, section, f"{where} {section}.{table_name}")


def sweep_arm_name(arm: str, parameter: str, value: Any) -> str:
    return f"{arm}-{parameter}{value:g}" if isinstance(value, float) else f"{arm}-{parameter}{value}"


def _expand_sweep(suite: Suite, sweep: Any, where: str) -> None:
    """Replace the swept arm by one arm per value; record which arm holds which value."""
    if not isinstance(sweep, dict):
        raise SuiteError(f"{where}: [sweep] must be a table")
    _check_keys(sweep, {"arm", "parameter", "values", "select_seeds"}, f"{where} [sweep]")
    arm = _require(sweep, "arm", str, f"{where} [sweep]")
    parameter = _require(sweep, "parameter", str, f"{where} [sweep]")
    values = _require(sweep, "values", list, f"{where} [sweep]")
    if arm not in suite.arms or arm == suite.baseline:
        raise SuiteError(f"{where} [sweep]: arm {arm!r} must be one of the non-baseline optimizers {suite.arms}")
    if not values or parameter in ARM_KEYS:
        raise SuiteError(f"{where} [sweep]: needs a hyperparameter name and a non-empty list of values")
    generated = {}
    for value in values:
        name = _name(sweep_arm_name(arm, parameter, value), f"arm for {parameter} = {value!r}", f"{where} [sweep]")
        if name in generated or name in suite.arms:
            raise SuiteError(f"{where} [sweep]: the value {value!r} makes the arm {name!r} twice")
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
    if "select_seeds" in sweep:
        suite.sweep["select_seeds"] = _select_seeds(sweep["select_seeds"], suite.seeds, f"{where} [sweep]")


def _select_seeds(value: Any, seeds: list[int], where: str) -> list[int]:
    """The seeds that choose the best value; the suite's other seeds, never seen by the choice, test it."""
    chosen = _seeds(value, f"{where} select_seeds")
    if isinstance(value, int):
        chosen = seeds[: len(chosen)]
    outside = sorted(set(chosen) - set(seeds))
    if outside:
        raise SuiteError(f"{where}: select_seeds {outside} are not among the suite's seeds {seeds}")
    if len(chosen) >= len(seeds):
        raise SuiteError(
            f"{where}: select_seeds must leave fresh seeds to test the chosen value (the suite has {seeds})"
        )
    return sorted(chosen)
