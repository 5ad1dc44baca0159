"""Registries of tasks, checkpoints, algorithms, optimizers, executors and loggers.

Each registry reads one entry-point group. The project declares its own built-ins in its
pyproject under the same groups, so third-party plugins and built-ins take one path.
Entry points are scanned on first use and loaded only when a name is looked up; a plugin that
fails to import is recorded (by name and distribution) and never breaks the rest. Every item is
checked against the cheap part of its kind's contract (:mod:`adpo_bench.contracts`) when it is
registered in-process and when its entry point is first loaded; one that fails is refused with a
message saying what is wrong, and ``adpo-bench check`` runs the full contract
(:mod:`adpo_bench.conformance`).

Set ``ADPO_BENCH_DISABLE_PLUGIN_AUTOLOAD=1`` to load only this project's own entry points.
"""

from __future__ import annotations

import difflib
import importlib.metadata as metadata
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from adpo_bench import contracts
from adpo_bench.specs import CheckpointSpec, TaskSpec

T = TypeVar("T")

DISABLE_AUTOLOAD_ENV = "ADPO_BENCH_DISABLE_PLUGIN_AUTOLOAD"
OWN_DISTRIBUTION = "adpo-bench"
IN_PROCESS = "<in-process>"
LOCAL = "<local>"  # entries a user registered on this machine (checkpoints: adpo_bench.checkpoints.local)


class RegistryError(LookupError):
    """A name that cannot be resolved: unknown, conflicting, or a plugin that failed to load."""


@dataclass
class _Entry:
    name: str
    distribution: str
    value: str  # "module:attr" for entry points, repr for in-process objects
    loader: Callable[[], Any] | None
    obj: Any = None
    loaded: bool = False
    error: str | None = None


def _normalise(dist_name: str) -> str:
    return dist_name.lower().replace("_", "-").replace(".", "-")


def _autoload_enabled() -> bool:
    return os.environ.get(DISABLE_AUTOLOAD_ENV, "").strip().lower() in ("", "0", "false", "no")


class Registry(Generic[T]):
    """Name → object registry backed by one entry-point group plus in-process registrations."""

    def __init__(
        self,
        kind: str,
        group: str,
        validate: Callable[[str, Any], None] | None = None,
        local: Callable[[], Iterable[tuple[str, str, Callable[[], Any]]]] | None = None,
    ) -> None:
        self.kind = kind
        self.group = group
        self._validate = validate
        self._local = local
        self._local_problem: str | None = None
        self._entries: dict[str, _Entry] = {}
        self._conflicts: dict[str, list[str]] = {}
        self._scanned = False

    # --- discovery -------------------------------------------------------------------------
    def _scan(self) -> None:
        if self._scanned:
            return
        self._scanned = True
        autoload = _autoload_enabled()
        for ep in metadata.entry_points(group=self.group):
            dist = ep.dist.name if ep.dist is not None else "<unknown distribution>"
            if not autoload and _normalise(dist) != OWN_DISTRIBUTION:
                continue
            self._add(_Entry(name=ep.name, distribution=dist, value=ep.value, loader=ep.load))
        if self._local is not None:
            try:
                local_entries = list(self._local())
            except Exception as exc:  # an unreadable local manifest must not hide the packages' entries
                self._local_problem = str(exc)
                local_entries = []
            for name, value, loader in local_entries:
                self._add(_Entry(name=name, distribution=LOCAL, value=value, loader=loader))

    def _add(self, entry: _Entry) -> None:
        existing = self._entries.get(entry.name)
        if existing is not None and existing.distribution != entry.distribution:
            claimants = self._conflicts.setdefault(entry.name, [existing.distribution])
            claimants.append(entry.distribution)
            return
        self._entries[entry.name] = entry

    def refresh(self) -> None:
        """Forget entry-point scans (keeps in-process registrations); for tests and notebooks."""
        kept = {n: e for n, e in self._entries.items() if e.distribution == IN_PROCESS}
        self._entries, self._conflicts, self._scanned, self._local_problem = {}, {}, False, None
        self._scan()
        for name, entry in kept.items():
            self._entries[name] = entry

    # --- public API ------------------------------------------------------------------------
    def register(self, name: str, obj: T, *, override: bool = False) -> None:
        """Register ``obj`` under ``name`` in this process."""
        self._scan()
        if name in self._entries and not override:
            raise RegistryError(
                f"{self.kind} {name!r} is already registered by {self._entries[name].distribution}; "
                "pass override=True to replace it"
            )
        if self._validate is not None:
            self._validate(name, obj)
        self._conflicts.pop(name, None)
        self._entries[name] = _Entry(name, IN_PROCESS, repr(obj), None, obj=obj, loaded=True)

    def unregister(self, name: str) -> None:
        self._scan()
        self._entries.pop(name, None)
        self._conflicts.pop(name, None)

    def names(self) -> list[str]:
        self._scan()
        return sorted(set(self._entries) | set(self._conflicts))

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self.names()

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def distribution(self, name: str) -> str:
        self._scan()
        if name in self._conflicts:
            return " + ".join(self._conflicts[name])
        return self._entry(name).distribution

    def origin(self, name: str) -> str:
        """What ``name`` was loaded from: the entry point's ``module:attr``, or the in-process object's repr."""
        self._scan()
        return self._entry(name).value

    def get(self, name: str) -> T:
        self._scan()
        if name in self._conflicts:
            both = " and ".join(repr(d) for d in self._conflicts[name])
            raise RegistryError(f"{self.kind} {name!r} is claimed by two distributions: {both}")
        entry = self._entry(name)
        if not entry.loaded:
            self._load(entry)
        if entry.error is not None:
            raise RegistryError(f"{self.kind} plugin {name!r} from distribution {entry.distribution!r} {entry.error}")
        return entry.obj  # type: ignore[no-any-return]

    def local_problem(self) -> str | None:
        """Why this machine's own entries (the local checkpoint manifest) could not be read, if they could not."""
        self._scan()
        return self._local_problem

    def problems(self) -> dict[str, str]:
        """Every name that cannot be used, with why; loads all entries to find out."""
        out: dict[str, str] = {}
        for name in self.names():
            try:
                self.get(name)
            except RegistryError as exc:
                out[name] = str(exc)
        return out

    # --- internals -------------------------------------------------------------------------
    def _entry(self, name: str) -> _Entry:
        try:
            return self._entries[name]
        except KeyError:
            raise RegistryError(self._unknown_message(name)) from None

    def _unknown_message(self, name: str) -> str:
        known = self.names()
        close = difflib.get_close_matches(name, known, n=3, cutoff=0.5)
        hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
        listing = ", ".join(known) if known else "none registered"
        problem = f"; {self._local_problem}" if self._local_problem else ""
        return f"unknown {self.kind} {name!r}{hint} (known: {listing}){problem}"

    def _load(self, entry: _Entry) -> None:
        entry.loaded = True
        assert entry.loader is not None
        try:
            obj = entry.loader()
        except SystemExit as exc:  # sys.exit() in a plugin's import: one more broken plugin, not the command's end
            entry.error = f"failed to load: it called sys.exit({exc.code!r}) as it was imported"
            return
        except Exception as exc:  # a broken plugin must not break the rest
            entry.error = f"failed to load: {type(exc).__name__}: {exc}"
            return
        if self._validate is not None:
            try:
                self._validate(entry.name, obj)
            except Exception as exc:
                entry.error = f"is refused: {exc}"
                return
        entry.obj = obj


def _require_callable(name: str, obj: Any) -> None:
    if not callable(obj):
        raise TypeError(f"{name!r} must be callable, got {type(obj).__name__}")


tasks: Registry[TaskSpec] = Registry("task", "adpo_bench.tasks", contracts.check_task)


def _local_checkpoints() -> Iterable[tuple[str, str, Callable[[], Any]]]:
    from adpo_bench.checkpoints import local

    return local.entries()


checkpoints: Registry[CheckpointSpec] = Registry(
    "checkpoint", "adpo_bench.checkpoints", contracts.check_checkpoint, _local_checkpoints
)
algorithms: Registry[Any] = Registry("algorithm", "adpo_bench.algorithms", contracts.check_algorithm)
optimizers: Registry[Any] = Registry("optimizer", "adpo_bench.optimizers", contracts.check_optimizer)
executors: Registry[Any] = Registry("executor", "adpo_bench.executors", contracts.check_executor)
loggers: Registry[Any] = Registry("logger", "adpo_bench.loggers", contracts.check_logger)

ALL: dict[str, Registry[Any]] = {
    "tasks": tasks,
    "checkpoints": checkpoints,
    "algorithms": algorithms,
    "optimizers": optimizers,
    "executors": executors,
    "loggers": loggers,
}
