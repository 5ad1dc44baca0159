"""Plan-time checks of a suite's values against what will receive them.

An algorithm table's values are checked against the field types of the algorithm's ``Config``
dataclass, an optimizer arm's hyperparameters against the signature of its optimizer factory
(a factory taking ``**hyperparameters`` that is annotated to return an optimizer class is read
as that class), so that a wrong type, a misspelt key or a key the harness passes itself is an
error naming the suite file, the table and the key before any cell exists.
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import types
import typing
from collections.abc import Callable, Sequence
from typing import Any

import torch

from adpo_bench.harness.suite import SuiteError

# passed by the harness to every optimizer factory: the role's parameters and the algorithm's lr
HARNESS_ARGUMENTS = {"params": "the role's parameters", "lr": "the algorithm's learning rate for the role"}
PROBE_LR = 1e-3


def conforms(value: Any, annotation: Any) -> bool:
    """Whether a TOML value fits ``annotation`` (an int fits a float; a list fits a tuple)."""
    if annotation is Any or annotation is inspect.Parameter.empty:
        return True
    if annotation is None or annotation is type(None):
        return value is None
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Union or origin is types.UnionType:
        return any(conforms(value, a) for a in args)
    if origin is typing.Literal:
        return value in args
    if annotation is bool:
        return isinstance(value, bool)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if annotation is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if origin in (tuple, list, Sequence) or annotation in (tuple, list):
        if not isinstance(value, list | tuple):
            return False
        if origin is tuple and args and args[-1] is not Ellipsis:
            return len(value) == len(args) and all(conforms(v, a) for v, a in zip(value, args, strict=True))
        return all(conforms(v, args[0]) for v in value) if args else True
    if origin is dict or annotation is dict:
        return isinstance(value, dict)
    if isinstance(annotation, type):
        return isinstance(value, annotation)
    return True  # an annotation this check cannot read: leave it to the receiver


def describe(annotation: Any) -> str:
    if isinstance(annotation, type) and not typing.get_args(annotation):
        return annotation.__name__
    return str(annotation).replace("typing.", "").replace("NoneType", "None")


def _hints(obj: Any) -> dict[str, Any]:
    try:
        return typing.get_type_hints(obj)
    except Exception:  # unresolvable forward references: fall back to the defaults' types
        return {}


def _did_you_mean(key: str, known: Sequence[str]) -> str:
    close = difflib.get_close_matches(key, list(known), n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def check_algorithm_table(algorithm: str, config_cls: type, table: dict[str, Any], where: str) -> None:
    """Every key a field of ``config_cls`` and every value of its field's type."""
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    hints = _hints(config_cls)
    for key, value in table.items():
        if key not in fields:
            raise SuiteError(f"{where}: unknown {algorithm} parameter {key!r}{_did_you_mean(key, list(fields))}")
        annotation = hints.get(key, _default_type(fields[key].default))
        if not conforms(value, annotation):
            raise SuiteError(f"{where}: {key!r} must be {describe(annotation)}, got {value!r}")


def _default_type(default: Any) -> Any:
    if default is None or default is dataclasses.MISSING or default is inspect.Parameter.empty:
        return Any
    return float if isinstance(default, float) else type(default)


def _target(factory: Callable[..., Any]) -> Callable[..., Any]:
    """What receives the hyperparameters: the factory, or the optimizer class it forwards them to."""
    try:
        parameters = inspect.signature(factory).parameters.values()
    except (TypeError, ValueError):
        return factory
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        returned = _hints(factory).get("return")
        if isinstance(returned, type) and issubclass(returned, torch.optim.Optimizer):
            return returned
    return factory


def check_optimizer_table(optimizer: str, factory: Callable[..., Any], table: dict[str, Any], where: str) -> None:
    """Keys the optimizer accepts, none the harness passes itself, values of the annotated types."""
    for key in table:
        if key in HARNESS_ARGUMENTS:
            raise SuiteError(
                f"{where}: {key!r} is passed by the harness ({HARNESS_ARGUMENTS[key]}); "
                "set the learning rate in the algorithm's table, e.g. actor_lr"
            )
    target = _target(factory)
    try:
        signature = inspect.signature(target)
    except (TypeError, ValueError):
        return
    parameters = {
        name: p
        for name, p in signature.parameters.items()
        if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
        and name not in HARNESS_ARGUMENTS
    }
    open_ended = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in signature.parameters.values())
    hints = _hints(target.__init__ if isinstance(target, type) else target)  # type: ignore[misc]
    for key, value in table.items():
        if key not in parameters:
            if open_ended:
                continue
            known = ", ".join(parameters)
            raise SuiteError(
                f"{where}: optimizer {optimizer!r} takes no hyperparameter {key!r}"
                f"{_did_you_mean(key, list(parameters))} (it takes {known})"
            )
        annotation = hints.get(key, _default_type(parameters[key].default))
        if not conforms(value, annotation):
            raise SuiteError(
                f"{where}: {key!r} of optimizer {optimizer!r} must be {describe(annotation)}, got {value!r}"
            )


def check_optimizer_builds(
    optimizer: str, factory: Callable[..., Any], hyperparameters: dict[str, Any], where: str
) -> None:
    """Build the optimizer once over a probe parameter, so that it refuses bad values here, not in a cell."""
    probe = torch.nn.Parameter(torch.zeros(2))
    try:
        factory([probe], lr=PROBE_LR, **hyperparameters)
    except Exception as exc:
        raise SuiteError(f"{where}: optimizer {optimizer!r} refuses {hyperparameters}: {exc}") from None
