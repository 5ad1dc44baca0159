"""The checkpoints that ship with the package, read from ``builtin/manifest.toml``.

Each is exposed as a module attribute (``reach-medium-bc`` → ``REACH_MEDIUM_BC``) so that the
project's own entry points can name it exactly as a plugin would.
"""

from __future__ import annotations

import functools
import importlib.resources
import tomllib
from pathlib import Path
from typing import Any

from adpo_bench.specs import CheckpointSpec

FOLDER = Path(str(importlib.resources.files("adpo_bench") / "checkpoints" / "builtin"))
MANIFEST = FOLDER / "manifest.toml"


@functools.lru_cache(maxsize=1)
def manifest() -> dict[str, dict[str, Any]]:
    return tomllib.loads(MANIFEST.read_text()) if MANIFEST.exists() else {}


def spec(name: str) -> CheckpointSpec:
    entry = manifest()[name]
    return CheckpointSpec(
        name=name,
        task=entry["task"],
        path=FOLDER / entry["file"],
        sha256=entry["sha256"],
        dataset=entry["dataset"],
        rebuild=entry["rebuild"],
        extra={k: v for k, v in entry.items() if k not in ("task", "file", "sha256", "dataset", "rebuild")},
    )


def attribute_name(name: str) -> str:
    return name.upper().replace("-", "_")


def __getattr__(attr: str) -> CheckpointSpec:
    for name in manifest():
        if attribute_name(name) == attr:
            return spec(name)
    raise AttributeError(f"no built-in checkpoint for attribute {attr!r} in {MANIFEST}")
