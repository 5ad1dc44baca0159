"""The cheap part of each plugin contract: what an item must be before anything is built from it.

The registries call these at registration and when an entry point is first loaded, so an item that
cannot work is refused there with one message naming what is wrong, instead of failing later deep
inside a cell. ``adpo-bench check`` (:mod:`adpo_bench.conformance`) runs them too, then the
expensive part: building, stepping and round-tripping the item.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import os
import re
from collections.abc import Callable
from typing import Any

from adpo_bench.names import PATTERN_TEXT, is_valid_name
from adpo_bench.specs import CheckpointSpec, TaskSpec

# the rows of a cell's curve that a task's score_metric may name (report/collect.py reads them)
SCORE_METRICS = ("normalized_score", "success_rate", "eval_return_mean")
SHA256 = re.compile(r"[0-9a-f]{64}")


class ContractError(TypeError):
    """An item that cannot fulfil its kind's contract."""


def _what(obj: Any) -> str:
    if isinstance(obj, type):
        return f"the class {obj.__module__}.{obj.__qualname__}"
    return f"a {type(obj).__name__}"


def _binds(factory: Callable[..., Any], *args: Any, **kwargs: Any) -> str | None:
    """Why ``factory`` cannot be called with these arguments, or None (also when it has no readable signature)."""
    try:
        signature = inspect.signature(factory)
    except (TypeError, ValueError):
        return None
    try:
        signature.bind(*args, **kwargs)
    except TypeError as exc:
        return str(exc)
    return None


FIRST_OPTIMIZER_VERSION = 1


def check_optimizer(name: str, obj: Any) -> None:
    """A callable ``(params, lr=…, **hyperparameters) -> torch.optim.Optimizer``."""
    if not callable(obj):
        raise ContractError(f"optimizer {name!r} must be callable (params, lr, **hyperparameters), got {_what(obj)}")
    problem = _binds(obj, [], lr=1e-3)
    if problem is not None:
        raise ContractError(f"optimizer {name!r} cannot be called as (params, lr=...): {problem}")
    version = getattr(obj, "version", FIRST_OPTIMIZER_VERSION)
    if isinstance(version, bool) or not isinstance(version, int) or version < FIRST_OPTIMIZER_VERSION:
        raise ContractError(f"optimizer {name!r}: version must be an int >= {FIRST_OPTIMIZER_VERSION}, got {version!r}")


def optimizer_version(obj: Any) -> int:
    """An optimizer's version (its ``version`` attribute; 1 where it has none). Bump it whenever its
    arithmetic changes, so that stored cells of the old arithmetic are not reused."""
    return int(getattr(obj, "version", FIRST_OPTIMIZER_VERSION))


def check_executor(name: str, obj: Any) -> None:
    """A callable ``(workers=…, threads=…, **options)`` whose result has ``run(jobs, on_done)``."""
    if not callable(obj):
        raise ContractError(f"executor {name!r} must be callable (workers, threads, **options), got {_what(obj)}")
    problem = _binds(obj, workers=1, threads=None)
    if problem is not None:
        raise ContractError(f"executor {name!r} cannot be called as (workers=..., threads=...): {problem}")
    if isinstance(obj, type) and not callable(getattr(obj, "run", None)):
        raise ContractError(f"executor {name!r}: {_what(obj)} has no run(jobs, on_done) method")


def check_logger(name: str, obj: Any) -> None:
    """A callable ``(run: LoggerRun)`` whose result has ``log(prefix, row, step)`` and ``close()``."""
    if not callable(obj):
        raise ContractError(f"logger {name!r} must be callable (run), got {_what(obj)}")
    problem = _binds(obj, None)
    if problem is not None:
        raise ContractError(f"logger {name!r} cannot be called as (run): {problem}")


def check_algorithm(name: str, obj: Any) -> None:
    """A subclass of :class:`~adpo_bench.algorithms.base.Algorithm` with ``name``, ``roles`` and a
    dataclass ``Config`` whose every field has a default."""
    from adpo_bench.algorithms.base import Algorithm

    if not (isinstance(obj, type) and issubclass(obj, Algorithm)):
        raise ContractError(
            f"algorithm {name!r} must be a subclass of adpo_bench.algorithms.base.Algorithm, got {_what(obj)}"
        )
    where = f"algorithm {name!r} ({_what(obj)})"
    if not isinstance(getattr(obj, "name", None), str) or not obj.name:
        raise ContractError(f"{where} must set the class attribute name = '...'")
    if not isinstance(getattr(obj, "version", None), int):
        raise ContractError(f"{where}: version must be an int")
    roles = getattr(obj, "roles", None)
    if not isinstance(roles, tuple) or not roles or not all(isinstance(r, str) and r for r in roles):
        raise ContractError(f"{where} must set roles to a non-empty tuple of role names, e.g. ('actor', 'critic')")
    if len(set(roles)) != len(roles):
        raise ContractError(f"{where}: roles {roles} names a role twice")
    config = getattr(obj, "Config", None)
    if not (isinstance(config, type) and dataclasses.is_dataclass(config)):
        raise ContractError(f"{where} must set Config to a dataclass of its hyperparameters")
    required = [
        f.name
        for f in dataclasses.fields(config)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    if required:
        raise ContractError(f"{where}: Config fields {required} have no default (suites set only what they change)")


def check_task(name: str, obj: Any) -> None:
    """A :class:`~adpo_bench.specs.TaskSpec` named as it is registered, with consistent dimensions and scoring."""
    if not isinstance(obj, TaskSpec):
        raise ContractError(f"task {name!r} must be a TaskSpec (adpo_bench.specs), got {_what(obj)}")
    where = f"task {name!r}"
    if obj.name != name:
        raise ContractError(f"{where}: its TaskSpec is named {obj.name!r}; register it under its own name")
    for field in ("version", "obs_dim", "act_dim", "act_steps", "max_episode_steps"):
        value = getattr(obj, field)
        if isinstance(value, bool) or not isinstance(value, int) or value < (0 if field == "version" else 1):
            raise ContractError(f"{where}: {field} must be a positive int, got {value!r}")
    if obj.max_episode_steps < obj.act_steps:
        raise ContractError(f"{where}: max_episode_steps {obj.max_episode_steps} is shorter than one chunk")
    if not callable(obj.make_env):
        raise ContractError(f"{where}: make_env must be callable (n_envs, seed, normalization)")
    if not (isinstance(obj.gamma, int | float) and 0.0 < obj.gamma <= 1.0):
        raise ContractError(f"{where}: gamma must lie in (0, 1], got {obj.gamma!r}")
    if obj.score_metric not in SCORE_METRICS:
        raise ContractError(f"{where}: score_metric must be one of {SCORE_METRICS}, got {obj.score_metric!r}")
    bounds = (obj.score_min, obj.score_max)
    if (bounds[0] is None) != (bounds[1] is None):
        raise ContractError(f"{where}: set both score_min and score_max, or neither")
    if bounds[0] is not None and bounds[1] is not None:
        if not all(isinstance(b, int | float) and math.isfinite(b) for b in bounds) or bounds[1] <= bounds[0]:
            raise ContractError(f"{where}: score_max must be a finite number above score_min, got {bounds}")
    if obj.score_metric == "normalized_score" and bounds[0] is None:
        raise ContractError(f"{where}: score_metric 'normalized_score' needs score_min and score_max")
    if obj.score_metric == "success_rate" and not obj.has_success:
        raise ContractError(f"{where}: score_metric 'success_rate' needs has_success = True")
    if obj.default_checkpoint is not None and not is_valid_name(obj.default_checkpoint):
        raise ContractError(f"{where}: default_checkpoint {obj.default_checkpoint!r} is not a valid name")
    if obj.unavailable is not None and not callable(obj.unavailable):
        raise ContractError(f"{where}: unavailable must be a callable giving a reason or None")


def check_checkpoint(name: str, obj: Any) -> None:
    """A :class:`~adpo_bench.specs.CheckpointSpec` named as it is registered, pinned by a sha256."""
    if not isinstance(obj, CheckpointSpec):
        raise ContractError(f"checkpoint {name!r} must be a CheckpointSpec (adpo_bench.specs), got {_what(obj)}")
    where = f"checkpoint {name!r}"
    if obj.name != name:
        raise ContractError(f"{where}: its CheckpointSpec is named {obj.name!r}; register it under its own name")
    if not is_valid_name(obj.task):
        raise ContractError(f"{where}: task {obj.task!r} is not a valid name ({PATTERN_TEXT})")
    if not isinstance(obj.path, os.PathLike):
        raise ContractError(f"{where}: path must be a pathlib.Path, got {_what(obj.path)}")
    if not isinstance(obj.sha256, str) or SHA256.fullmatch(obj.sha256) is None:
        raise ContractError(f"{where}: sha256 must be 64 lowercase hex digits, got {obj.sha256!r}")


BY_KIND: dict[str, Callable[[str, Any], None]] = {
    "tasks": check_task,
    "checkpoints": check_checkpoint,
    "algorithms": check_algorithm,
    "optimizers": check_optimizer,
    "executors": check_executor,
}
