"""Checkpoints a user pre-trained on this machine: ``adpo-bench pretrain TASK --register NAME``.

They live in ``$ADPO_BENCH_CHECKPOINTS`` (default ``~/.cache/adpo_bench/checkpoints``) beside a
``manifest.toml`` in the built-in manifest's format (task, file, sha256, dataset, rebuild), and
the checkpoint registry reads that manifest after the entry points, as the distribution
``<local>``: a local name that a package already registers is a conflict naming both. A
manifest entry's file must lie inside the folder.
"""

from __future__ import annotations

import json
import os
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from adpo_bench.fileio import CorruptFile, atomic_write_bytes, file_sha256
from adpo_bench.names import PathEscape, inside
from adpo_bench.specs import CheckpointSpec

CHECKPOINTS_ENV = "ADPO_BENCH_CHECKPOINTS"
KEYS = ("task", "file", "sha256", "dataset", "rebuild")


class LocalCheckpointError(CorruptFile):
    """The local checkpoint folder's manifest is unreadable, or an entry is not usable."""


def folder() -> Path:
    env = os.environ.get(CHECKPOINTS_ENV)
    return Path(env) if env else Path.home() / ".cache" / "adpo_bench" / "checkpoints"


def manifest_path() -> Path:
    return folder() / "manifest.toml"


def read_manifest() -> dict[str, dict[str, Any]]:
    path = manifest_path()
    if not path.exists():
        return {}
    try:
        return tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise LocalCheckpointError(f"{path} is not valid TOML ({exc}); fix or remove it") from None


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


def _toml_string(value: str) -> str:
    return json.dumps(value)  # a JSON string is a TOML basic string for the characters used here


def staging_path(name: str) -> Path:
    """Where ``pretrain --register`` writes the file before :func:`register` moves it into place."""
    return inside(folder(), f"{name}.{os.getpid()}.staging").with_suffix(".safetensors")


def register(name: str, staged: Path, *, task: str, dataset: str, rebuild: str) -> CheckpointSpec:
    """Move ``staged`` (the file :func:`staging_path` named) into the folder as ``<name>.safetensors`` and
    record it in the manifest."""
    target = inside(folder(), f"{name}.safetensors")
    entries_now = read_manifest()
    entries_now[name] = {
        "task": task,
        "file": target.name,
        "sha256": file_sha256(staged),
        "dataset": dataset,
        "rebuild": rebuild,
    }
    os.replace(staged, target)
    lines = ["# Checkpoints pre-trained on this machine (adpo-bench pretrain --register); read by the registry.", ""]
    for entry_name in sorted(entries_now):
        lines.append(f"[{entry_name}]")
        lines += [f"{key} = {_toml_string(str(entries_now[entry_name][key]))}" for key in KEYS]
        lines.append("")
    atomic_write_bytes(manifest_path(), "\n".join(lines).encode())
    return spec(name, entries_now[name])
