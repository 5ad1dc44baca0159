"""Pre-trained policy files: safetensors (no pickle), pinned by sha256, with provenance.

A file holds the ε-network's weights under ``network.*``, the normalisation bounds under
``normalization.*``, and in the safetensors header the JSON of the policy's
:class:`DiffusionConfig` and of its provenance (data set, its sha256, settings, command).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save

from adpo_bench.fileio import atomic_write_bytes, file_sha256
from adpo_bench.policy.diffusion import DiffusionConfig, DiffusionPolicy
from adpo_bench.specs import CheckpointSpec, TaskSpec
from adpo_bench.tasks.base import Normalization

FORMAT = "adpo_bench.diffusion_policy/1"


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, corrupt, or does not fit its task."""


def save_policy(
    path: str | Path, policy: DiffusionPolicy, normalization: Normalization, provenance: dict[str, Any]
) -> str:
    """Write ``policy`` to ``path`` atomically; returns the file's sha256."""
    path = Path(path)
    tensors = {f"network.{k}": v.detach().cpu().contiguous() for k, v in policy.network.state_dict().items()}
    for key, value in normalization.to_arrays().items():
        tensors[f"normalization.{key}"] = torch.from_numpy(np.asarray(value, dtype=np.float64))
    header = {
        "format": FORMAT,
        "config": json.dumps(policy.config.to_dict(), sort_keys=True),
        "provenance": json.dumps(provenance, sort_keys=True),
    }
    atomic_write_bytes(path, canonical_safetensors(save(tensors, metadata=header)))
    return file_sha256(path)


def canonical_safetensors(raw: bytes) -> bytes:
    """The same file with its JSON header's keys sorted: safetensors writes them in hash-map order,
    which changes from process to process, so equal policies would get different sha256s."""
    size = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8 : 8 + size])
    text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)  # the data section stays 8-byte aligned
    return len(text).to_bytes(8, "little") + text + raw[8 + size :]


def read_policy_file(path: str | Path) -> tuple[DiffusionPolicy, Normalization, dict[str, Any]]:
    """Load a policy file without checks against a spec; returns (policy, normalisation, provenance)."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint file {path} does not exist")
    try:
        from safetensors import safe_open

        with safe_open(str(path), framework="pt") as fh:
            header = fh.metadata() or {}
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"checkpoint file {path} is unreadable ({exc})") from exc
    if header.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint file {path} is not an adpo_bench policy (format {header.get('format')!r})")
    provenance = _header_object(header, "provenance", path)
    try:
        config = DiffusionConfig.from_dict(_header_object(header, "config", path))
        policy = DiffusionPolicy(config)
        network_state = {k.removeprefix("network."): v for k, v in tensors.items() if k.startswith("network.")}
        policy.network.load_state_dict(network_state)
        normalization = Normalization.from_arrays(
            {k.removeprefix("normalization."): v.numpy() for k, v in tensors.items() if k.startswith("normalization.")}
        )
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CheckpointError(
            f"checkpoint file {path}: its header does not describe its tensors ({type(exc).__name__}: {reason})"
        ) from None
    return policy, normalization, provenance


def _header_object(header: dict[str, str], key: str, path: Path) -> dict[str, Any]:
    """The JSON object a policy file's header holds under ``key``; :class:`CheckpointError` otherwise."""
    if key not in header:
        raise CheckpointError(f"checkpoint file {path}: its header lacks {key!r}")
    try:
        value = json.loads(header[key])
    except ValueError:
        raise CheckpointError(f"checkpoint file {path}: its header's {key!r} is not JSON") from None
    if not isinstance(value, dict):
        raise CheckpointError(f"checkpoint file {path}: its header's {key!r} is not a JSON object")
    return value


def load_checkpoint(spec: CheckpointSpec, task: TaskSpec) -> tuple[DiffusionPolicy, Normalization]:
    """Load a registered checkpoint after checking its sha256 and that its dimensions fit ``task``."""
    if not spec.path.exists():
        raise CheckpointError(f"checkpoint {spec.name!r}: file {spec.path} is missing; rebuild: {spec.rebuild}")
    actual = file_sha256(spec.path)
    if actual != spec.sha256:
        raise CheckpointError(
            f"checkpoint {spec.name!r}: sha256 {actual[:12]}… does not match the registered "
            f"{spec.sha256[:12]}…; the file is corrupt or was replaced (rebuild: {spec.rebuild})"
        )
    policy, normalization, _ = read_policy_file(spec.path)
    check_fits(spec.name, policy.config, task)
    return policy, normalization


def check_fits(name: str, config: DiffusionConfig, task: TaskSpec) -> None:
    expected = (task.obs_dim, task.act_dim, task.act_steps)
    actual = (config.obs_dim, config.act_dim, config.horizon)
    if actual != expected:
        raise CheckpointError(
            f"checkpoint {name!r} has (obs_dim, act_dim, horizon) = {actual} but task {task.name!r} needs {expected}"
        )
