"""What a result came from: package versions, plugin distributions, git commit, machine."""

from __future__ import annotations

import functools
import hashlib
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


def _git(root: Path, *args: str) -> str:
    """A read-only git command in ``root``; ``--no-optional-locks`` so that it never writes the index."""
    return subprocess.run(
        ["git", "--no-optional-locks", "-C", str(root), *args], capture_output=True, text=True, check=True, timeout=10
    ).stdout


@functools.lru_cache(maxsize=1)
def git_state() -> tuple[str | None, str | None]:
    """:func:`git_state_of` the checkout this package runs from."""
    return git_state_of(Path(__file__).resolve().parents[2])


def git_state_of(root: Path) -> tuple[str | None, str | None]:
    """(commit of the checkout at ``root``, with ``-dirty`` if tracked files have local changes; then the
    sha256 of the changed files' paths and contents, so that a dirty result still names the code it ran).

    Writes nothing into the checkout: ``git diff`` would refresh the index, so the changed files are
    hashed as they lie in the working tree."""
    try:
        commit = _git(root, "rev-parse", "HEAD").strip()
        changed = _git(root, "status", "--porcelain", "--untracked-files=no", "-z").split("\0")
    except (OSError, subprocess.SubprocessError):
        return None, None
    paths = sorted(_changed_paths(changed))
    if not paths:
        return commit, None
    digest = hashlib.sha256()
    for relative in paths:
        path = root / relative
        digest.update(relative.encode() + b"\0")
        digest.update(path.read_bytes() if path.is_file() else b"<deleted>")
        digest.update(b"\0")
    return commit + "-dirty", digest.hexdigest()


def _changed_paths(entries: list[str]) -> set[str]:
    """Paths of ``git status --porcelain -z`` entries; a rename's or copy's source path follows it unprefixed."""
    paths, skip = set(), False
    for entry in entries:
        if skip or len(entry) < 4:
            skip = False
            continue
        paths.add(entry[3:])
        skip = entry[0] in "RC"
    return paths


def git_commit() -> str | None:
    return git_state()[0]


def is_dirty(provenance: dict[str, Any]) -> bool:
    """Whether a recorded provenance names a checkout with uncommitted changes (or no commit at all)."""
    commit = provenance.get("git_commit")
    return not isinstance(commit, str) or commit.endswith("-dirty")


@functools.lru_cache(maxsize=1)
def math_path() -> dict[str, Any]:
    """What decides a result's floating point here: the CPU, the instruction set and libraries torch and
    numpy dispatch to (bit-identical results need the same of all of them, and the same thread count)."""
    import numpy as np
    import torch

    build = torch.__config__.show()
    blas = next(
        (part.split("=", 1)[1] for part in build.replace(",", " ").split() if part.startswith("BLAS_INFO=")), None
    )
    shown: Any = np.show_config(mode="dicts")  # type: ignore[call-arg, func-returns-value]
    numpy_blas = (shown or {}).get("Build Dependencies", {}).get("blas", {})
    return {
        "cpu_model": _cpu_model(),
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "torch_blas": blas,
        "torch_mkldnn": torch.backends.mkldnn.is_available(),
        "numpy_blas": f"{numpy_blas.get('name')} {numpy_blas.get('version')}",
    }


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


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
        "git_commit": git_state()[0],
        "git_diff_sha256": git_state()[1],
        "plugins": {
            "algorithm": plugin_record(registry.algorithms, cell.algorithm),
            "task": plugin_record(registry.tasks, cell.task),
            "checkpoint": plugin_record(registry.checkpoints, cell.config["checkpoint"]["name"]),
            "optimizers": [plugin_record(registry.optimizers, name) for name in optimizers],
        },
        "host": {"name": platform.node(), "machine": platform.machine(), "cpus": os.cpu_count()},
        "math": math_path(),
    }
