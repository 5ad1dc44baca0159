"""Checkpoints a user pre-trained on this machine: ``adpo-bench pretrain TASK --register NAME``.

They live in ``$ADPO_BENCH_CHECKPOINTS`` (default ``~/.cache/adpo_bench/checkpoints``) beside a
``manifest.toml`` in the built-in manifest's format (task, file, sha256, dataset, rebuild), and
the checkpoint registry reads that manifest after the entry points, as the distribution
``<local>``: a local name that a package already registers is a conflict naming both. A
manifest entry's file must lie inside the folder.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import tomli_w

from adpo_bench.fileio import CorruptFile, atomic_write_bytes, file_sha256
from adpo_bench.names import InvalidName, PathEscape, check_name, inside
from adpo_bench.specs import CheckpointSpec

CHECKPOINTS_ENV = "ADPO_BENCH_CHECKPOINTS"
KEYS = ("task", "file", "sha256", "dataset", "rebuild")
HEADER = "# Checkpoints pre-trained on this machine (adpo-bench pretrain --register); read by the registry.\n\n"


class LocalCheckpointError(CorruptFile):
    """The local checkpoint folder's manifest is unreadable, or an entry is not usable."""


def folder() -> Path:
    env = os.environ.get(CHECKPOINTS_ENV)
    return Path(env) if env else Path.home() / ".cache" / "adpo_bench" / "checkpoints"


def manifest_path() -> Path:
    return folder() / "manifest.toml"


def read_manifest() -> dict[str, dict[str, Any]]:
    """The manifest's entries by name; :class:`LocalCheckpointError` (one line) when it is not TOML, or an entry
    is not a table or its name is not a valid name (every entry's name is a file name and a registry name)."""
    path = manifest_path()
    if not path.exists():
        return {}
    try:
        manifest = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        reason = "not UTF-8 text" if isinstance(exc, UnicodeDecodeError) else f"not valid TOML: {exc}"
        raise LocalCheckpointError(f"{path} is malformed ({reason}); fix or remove it") from None
    for name, entry in manifest.items():
        try:
            check_name(name, "checkpoint name", f"{path}")
        except InvalidName as exc:
            raise LocalCheckpointError(f"{exc}; rename or remove that entry") from None
        if not isinstance(entry, dict):
            raise LocalCheckpointError(f"{path}: {name!r} is not a table; fix or remove it")
    return manifest


def spec(name: str, entry: dict[str, Any]) -> CheckpointSpec:
    missing = [key for key in KEYS if not isinstance(entry.get(key), str)]
    if missing:
        raise LocalCheckpointError(f"{manifest_path()} [{name}] lacks {', '.join(missing)}")
    try:
        path = inside(folder(), entry["file"])
    except PathEscape as exc:
        raise LocalCheckpointError(f"{manifest_path()} [{name}]: {exc}") from None
    return CheckpointSpec(
        name=name,
        task=entry["task"],
        path=path,
        sha256=entry["sha256"],
        dataset=entry["dataset"],
        rebuild=entry["rebuild"],
        extra={"local": True},
    )


def entries() -> Iterator[tuple[str, str, Any]]:
    """(name, value, loader) for every entry of the local manifest; a bad entry fails when it is looked up."""
    for name, entry in read_manifest().items():
        yield name, f"{manifest_path()} [{name}]", lambda name=name, entry=entry: spec(name, entry)


def staging_path(name: str) -> Path:
    """Where ``pretrain --register`` writes the file before :func:`register` moves it into place."""
    return inside(folder(), f"{name}.{os.getpid()}.staging").with_suffix(".safetensors")


@contextlib.contextmanager
def _manifest_lock() -> Iterator[None]:
    """Held while the manifest is read, changed and written, so that two registrations keep both entries.
    The folder itself is locked: the manifest is replaced by each write, and a lock file would be one more
    file in the user's folder."""
    folder().mkdir(parents=True, exist_ok=True)
    fd = os.open(folder(), os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing the last descriptor lets go of the lock


def register(name: str, staged: Path, *, task: str, dataset: str, rebuild: str) -> CheckpointSpec:
    """Move ``staged`` (the file :func:`staging_path` named) into the folder as ``<name>.safetensors`` and
    record it in the manifest."""
    check_name(name, "checkpoint name", "--register")
    target = inside(folder(), f"{name}.safetensors")
    entry = {"task": task, "file": target.name, "sha256": file_sha256(staged), "dataset": dataset, "rebuild": rebuild}
    with _manifest_lock():
        entries_now = read_manifest()
        entries_now[name] = entry
        os.replace(staged, target)
        text = tomli_w.dumps({entry_name: entries_now[entry_name] for entry_name in sorted(entries_now)})
        atomic_write_bytes(manifest_path(), (HEADER + text).encode())
    return spec(name, entry)
