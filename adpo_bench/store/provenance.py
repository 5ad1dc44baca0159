"""What a result came from: package versions, plugin distributions, git commit, machine."""

from __future__ import annotations

import functools
import importlib.metadata as metadata
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from adpo_bench import registry

if TYPE_CHECKING:
    from adpo_bench.harness.plan import Cell

PACKAGES = ("adpo-bench", "torch", "numpy", "scipy", "gymnasium", "mujoco", "minari", "safetensors")


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


@functools.lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The commit of the checkout this package runs from, with ``-dirty`` if it has local changes."""
    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("-dirty" if dirty else "")


def plugin_record(kind: registry.Registry[Any], name: str) -> dict[str, str | None]:
    """Where a registered item came from: its distribution and that distribution's installed version
    (None for in-process registrations), and the entry point (``module:attr``) it was loaded from."""
    dist = kind.distribution(name)
    return {
        "name": name,
        "distribution": dist,
        "version": _version(dist) if not dist.startswith("<") else None,
        "entry_point": kind.origin(name),
    }


def provenance(cell: Cell) -> dict[str, Any]:
    optimizers = sorted({entry["optimizer"] for entry in cell.config["optimizers"].values()})
    return {
        "packages": {name: _version(name) for name in PACKAGES},
        "python": sys.version.split()[0],
        "git_commit": git_commit(),
        "plugins": {
            "algorithm": plugin_record(registry.algorithms, cell.algorithm),
            "task": plugin_record(registry.tasks, cell.task),
            "checkpoint": plugin_record(registry.checkpoints, cell.config["checkpoint"]["name"]),
            "optimizers": [plugin_record(registry.optimizers, name) for name in optimizers],
        },
        "host": {"name": platform.node(), "machine": platform.machine(), "cpus": os.cpu_count()},
    }
