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
import math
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
    """Every key a field of ``config_cls``, every value of its field's type and within its range."""
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    hints = _hints(config_cls)
    for key, value in table.items():
        if key not in fields:
            raise SuiteError(f"{where}: unknown {algorithm} parameter {key!r}{_did_you_mean(key, list(fields))}")
        annotation = hints.get(key, _default_type(fields[key].default))
        if not conforms(value, annotation):
            raise SuiteError(f"{where}: {key!r} must be {describe(annotation)}, got {value!r}")
        check_range(key, value, where)


@dataclasses.dataclass(frozen=True)
class Range:
    """The numbers a parameter may take: ``least`` (excluded when ``open_below``) to ``most``."""

    least: float
    most: float
    open_below: bool = False

    def holds(self, value: float) -> bool:
        above = value > self.least if self.open_below else value >= self.least
        return above and value <= self.most

    def text(self) -> str:
        below = f"> {self.least:g}" if self.open_below else f">= {self.least:g}"
        return below if math.isinf(self.most) else f"{below} and <= {self.most:g}"


POSITIVE = Range(0.0, math.inf, open_below=True)
COUNT = Range(1, 10**6)  # a per-update count: its largest value still ends an update in reasonable time
FRACTION = Range(0.0, 1.0)
# By parameter name, for the built-in algorithms' and plugins' Config fields alike; a name ending in "_lr"
# or "_batch_size" takes the range of "lr" or "batch_size".
RANGES: dict[str, Range] = {
    "lr": POSITIVE,
    "batch_size": Range(1, 10**8),
    "update_epochs": Range(1, 10**4),
    "ft_denoising_steps": COUNT,
    "num_sample": COUNT,
    "action_gradient_steps": COUNT,
    "critic_update_ratio": COUNT,
    "buffer_size": Range(1, 10**9),
    "replay_ratio": Range(0.0, 10**4, open_below=True),
    "n_critic_warmup_itr": Range(0, 10**6),
    "gamma": Range(0.0, 1.0, open_below=True),
    "gae_lambda": FRACTION,
    "td_lambda": FRACTION,
    "td_alpha": FRACTION,
    "gamma_denoising": FRACTION,
    "expectile": Range(0.0, 1.0, open_below=True),
    "critic_tau": FRACTION,
    "target_ema_rate": FRACTION,
    "exploration_weight": FRACTION,
    "max_grad_norm": POSITIVE,
    "target_kl": POSITIVE,
}


def _range_of(key: str) -> Range | None:
    for suffix in ("lr", "batch_size"):
        if key == suffix or key.endswith(f"_{suffix}"):
            return RANGES[suffix]
    return RANGES.get(key)


def check_range(key: str, value: Any, where: str) -> None:
    """A number is finite (TOML's nan and inf are refused) and within ``key``'s range where it has one."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return
    if isinstance(value, float) and not math.isfinite(value):
        raise SuiteError(f"{where}: {key!r} must be a finite number, got {value!r}")
    bounds = _range_of(key)
    if bounds is not None and not bounds.holds(value):
        raise SuiteError(f"{where}: {key!r} must be {bounds.text()}, got {value!r}")


def check_device(device: str, where: str) -> None:
    """``device`` names a torch device this machine has: cpu, cuda or cuda:N below its GPU count, mps."""
    try:
        parsed = torch.device(device)
    except (RuntimeError, TypeError):
        raise SuiteError(f"{where}: 'device' {device!r} is not a torch device name (cpu, cuda, cuda:0, mps)") from None
    if parsed.type == "cpu":
        return
    if parsed.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count and (parsed.index is None or parsed.index < count):
            return
        have = f"{count} CUDA device(s), cuda:0 to cuda:{count - 1}" if count else "no CUDA device"
        raise SuiteError(f"{where}: 'device' {device!r} is not on this machine, which has {have}")
    if parsed.type == "mps" and torch.backends.mps.is_available():
        return
    raise SuiteError(f"{where}: 'device' {device!r} is not available on this machine")


def mistyped_keywords(factory: Callable[..., Any], options: dict[str, Any]) -> list[str]:
    """``KEY: must be TYPE, got VALUE`` for each value of ``options`` not of the type its parameter of
    ``factory`` is annotated with."""
    hints = _hints(factory.__init__ if isinstance(factory, type) else factory)  # type: ignore[misc]
    return [
        f"{key}: must be {describe(hints[key])}, got {value!r}"
        for key, value in options.items()
        if key in hints and not conforms(value, hints[key])
    ]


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
        if isinstance(value, float) and not math.isfinite(value):
            raise SuiteError(f"{where}: {key!r} of optimizer {optimizer!r} must be a finite number, got {value!r}")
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
