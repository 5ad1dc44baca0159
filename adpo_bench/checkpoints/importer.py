"""Bring a diffusion policy trained elsewhere into the project's policy file (``adpo-bench checkpoint import``).

What a source must hold:

* **weights**: an ε-network state dict, in a ``.safetensors`` file or a ``torch.save`` file (read with
  ``weights_only=True``; a dict with ``ema`` or ``model`` inside, as the DPPO reference saves, takes
  ``ema`` first). Its layout is the project's own (``network.`` + the names of
  :class:`~adpo_bench.policy.networks.DiffusionMLP`, the prefix optional), or with ``--from dppo``
  the DPPO reference's ``DiffusionMLP`` under ``network.``: ``time_embedding.{1,3}``,
  ``mlp_mean.layers.{0, i.l1, i.l2, last}`` (residual) or ``mlp_mean.moduleList.{i}.linear_1``
  (plain), and ``cond_mlp.moduleList.{i}.linear_1`` where the observation is encoded. Every other
  key (a fine-tuned ``actor_ft.*``, ``critic.*``) is ignored and counted.
* **normalization**: an ``.npz`` with ``obs_min``, ``obs_max`` (the task's observation size) and
  ``action_min``, ``action_max`` (the DPPO reference's names) or ``act_min``, ``act_max`` (the
  action size): the bounds the policy's observations and actions were scaled to [-1, 1] with,
  ``2·((x − min)/(max − min + 1e-6) − 0.5)``.

The network's sizes are read from the weights and checked against the task (observation and
action sizes, the chunk length). Two things the weights cannot tell are options: the activation
(default: the task's pre-training activation) and the number of denoising steps K (default 20, the
reference's). For the DPPO layout, the converted network's ε prediction is compared with an
independent forward pass of the source weights in the reference's architecture.
"""

from __future__ import annotations

import math
import pickle
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from safetensors import SafetensorError
from safetensors.torch import load_file
from torch import Tensor

from adpo_bench.checkpoints.io import CheckpointError, check_fits, read_policy_file, save_policy
from adpo_bench.fileio import file_sha256
from adpo_bench.policy.diffusion import DiffusionConfig, DiffusionPolicy
from adpo_bench.policy.networks import ACTIVATIONS
from adpo_bench.specs import TaskSpec
from adpo_bench.tasks.base import Normalization

LAYOUTS = ("native", "dppo")
EPS_CHECK_SAMPLES = 256
EPS_TOLERANCE = 1e-5
NORMALIZATION_NAMES = {
    "obs_min": ("obs_min",),
    "obs_max": ("obs_max",),
    "act_min": ("action_min", "act_min"),
    "act_max": ("action_max", "act_max"),
}

_DPPO_RULES: list[tuple[re.Pattern[str], Callable[[re.Match[str]], str]]] = [
    (re.compile(r"time_embedding\.([13])\.(weight|bias)"), lambda m: f"time_embedding.{m[1]}.{m[2]}"),
    (re.compile(r"mlp_mean\.layers\.(\d+)\.(weight|bias)"), lambda m: f"body.net.{m[1]}.{m[2]}"),
    (re.compile(r"mlp_mean\.layers\.(\d+)\.(l[12])\.(weight|bias)"), lambda m: f"body.net.{m[1]}.{m[2]}.{m[3]}"),
    (re.compile(r"mlp_mean\.moduleList\.(\d+)\.linear_1\.(weight|bias)"), lambda m: f"body.{2 * int(m[1])}.{m[2]}"),
    (
        re.compile(r"cond_mlp\.moduleList\.(\d+)\.linear_1\.(weight|bias)"),
        lambda m: f"cond_encoder.{2 * int(m[1])}.{m[2]}",
    ),
]


@dataclass(frozen=True)
class Imported:
    path: Path
    sha256: str
    config: DiffusionConfig
    layout: str
    ignored_keys: int
    eps_max_delta: float | None  # against the source's own forward pass (known layouts only)


# --- reading the source --------------------------------------------------------------------
def read_weights(path: str | Path) -> dict[str, Tensor]:
    """A flat ``name → tensor`` dict from a safetensors or torch file (``ema`` before ``model`` inside)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"weights file {path} does not exist")
    try:
        if path.suffix == ".safetensors":
            data: Any = load_file(str(path))
        else:
            data = torch.load(path, map_location="cpu", weights_only=True)
    except (SafetensorError, OSError, RuntimeError, ValueError, EOFError, pickle.UnpicklingError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(
            f"weights file {path} is unreadable as safetensors or torch.load(weights_only): {first}"
        ) from None
    for key in ("ema", "model"):
        if isinstance(data, dict) and isinstance(data.get(key), dict):
            data = data[key]
            break
    if not isinstance(data, dict) or not data or not all(isinstance(v, Tensor) for v in data.values()):
        raise CheckpointError(f"weights file {path} holds no state dict of tensors (nor one under 'ema' or 'model')")
    return {str(k): v for k, v in data.items()}


def read_normalization(path: str | Path, task: TaskSpec) -> Normalization:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"normalization file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: np.asarray(npz[k]) for k in npz.files}
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"normalization file {path} is not a readable .npz ({exc})") from None
    bounds: dict[str, np.ndarray] = {}
    for ours, names in NORMALIZATION_NAMES.items():
        found = [n for n in names if n in arrays]
        if not found:
            raise CheckpointError(f"normalization file {path} lacks {' or '.join(names)} (it holds {sorted(arrays)})")
        dim = task.obs_dim if ours.startswith("obs") else task.act_dim
        value = arrays[found[0]].astype(np.float64).reshape(-1)
        if value.shape != (dim,) or not np.isfinite(value).all():
            raise CheckpointError(
                f"normalization {found[0]} in {path} has {arrays[found[0]].size} values (finite: "
                f"{bool(np.isfinite(value).all())}), task {task.name!r} needs {dim} finite ones"
            )
        bounds[ours] = value
    for side in ("obs", "act"):
        if (bounds[f"{side}_max"] < bounds[f"{side}_min"]).any():
            raise CheckpointError(f"normalization in {path}: some {side} max lies below its min")
    return Normalization.from_arrays(bounds)


# --- layouts -------------------------------------------------------------------------------
def network_part(source: dict[str, Tensor]) -> tuple[dict[str, Tensor], int]:
    """The ``network.`` entries without the prefix (all entries when none has it), and how many were left out."""
    prefixed = {k.removeprefix("network."): v for k, v in source.items() if k.startswith("network.")}
    if not prefixed:
        return dict(source), 0
    return prefixed, len(source) - len(prefixed)


def from_dppo(network: dict[str, Tensor]) -> dict[str, Tensor]:
    """The DPPO reference's ``DiffusionMLP`` state dict renamed to the project's module names."""
    out = {}
    for key, value in network.items():
        for pattern, rename in _DPPO_RULES:
            match = pattern.fullmatch(key)
            if match:
                out[rename(match)] = value
                break
        else:
            raise CheckpointError(
                f"--from dppo: key network.{key} is not part of the DPPO DiffusionMLP this command knows "
                "(time embedding, mlp_mean residual or plain layers, cond_mlp; no layer norm or dropout)"
            )
    return out


def _indexed(state: dict[str, Tensor], pattern: str) -> list[tuple[int, Tensor]]:
    compiled = re.compile(pattern)
    found = [(int(m[1]), v) for k, v in state.items() if (m := compiled.fullmatch(k))]
    return sorted(found, key=lambda item: item[0])


def infer_config(
    state: dict[str, Tensor], task: TaskSpec, *, activation: str, denoising_steps: int, denoised_clip: float
) -> DiffusionConfig:
    """The :class:`DiffusionConfig` the weights' shapes imply, checked against ``task``."""
    try:
        time_dim = int(state["time_embedding.1.weight"].shape[1])
    except KeyError:
        raise CheckpointError("the weights hold no time_embedding.1.weight: not a DiffusionMLP ε-network") from None
    cond = [w.shape for _, w in _indexed(state, r"cond_encoder\.(\d+)\.weight")]
    cond_mlp_dims = tuple(int(s[0]) for s in cond)
    if cond and int(cond[0][1]) != task.obs_dim:
        raise CheckpointError(
            f"the observation encoder takes {cond[0][1]} inputs, task {task.name!r} has {task.obs_dim}"
        )
    residual = "body.net.0.weight" in state
    if residual:
        linears = _indexed(state, r"body\.net\.(\d+)\.weight")
        blocks = {i for i, _ in _indexed(state, r"body\.net\.(\d+)\.l1\.weight")}
        width = int(linears[0][1].shape[0])
        mlp_dims = (width,) * (1 + 2 * len(blocks))
    else:
        linears = _indexed(state, r"body\.(\d+)\.weight")
        if not linears:
            raise CheckpointError("the weights hold no body layers (body.net.* or body.N.*)")
        mlp_dims = tuple(int(w.shape[0]) for _, w in linears[:-1])
    in_dim, out_dim = int(linears[0][1].shape[1]), int(linears[-1][1].shape[0])
    if out_dim % task.act_dim:
        raise CheckpointError(f"the network outputs {out_dim} numbers, not a chunk of {task.act_dim}-D actions")
    horizon = out_dim // task.act_dim
    cond_dim = cond_mlp_dims[-1] if cond_mlp_dims else task.obs_dim
    expected = task.act_dim * horizon + time_dim + cond_dim
    if in_dim != expected:
        raise CheckpointError(
            f"the network takes {in_dim} inputs, but task {task.name!r} gives {task.act_dim}·{horizon} actions + "
            f"{time_dim} time features + {cond_dim} observation features = {expected}"
        )
    if activation.lower() not in ACTIVATIONS:
        raise CheckpointError(f"unknown activation {activation!r}; choose from {sorted(ACTIVATIONS)}")
    config = DiffusionConfig(
        obs_dim=task.obs_dim,
        act_dim=task.act_dim,
        horizon=horizon,
        denoising_steps=denoising_steps,
        mlp_dims=mlp_dims,
        time_dim=time_dim,
        activation=activation.lower(),
        residual=residual,
        denoised_clip=denoised_clip,
        cond_mlp_dims=cond_mlp_dims,
    )
    check_fits("imported", config, task)
    return config


# --- the DPPO reference's forward pass, for the ε check ------------------------------------
_FUNCTIONAL: dict[str, Callable[[Tensor], Tensor]] = {"relu": F.relu, "mish": F.mish, "elu": F.elu, "gelu": F.gelu}


def _act(name: str) -> Callable[[Tensor], Tensor]:
    return _FUNCTIONAL[name]


def dppo_epsilon(network: dict[str, Tensor], x: Tensor, t: Tensor, obs: Tensor, activation: str) -> Tensor:
    """ε of the DPPO reference's ``DiffusionMLP`` computed straight from its (unrenamed) weights."""
    act = _act(activation)
    batch, horizon, act_dim = x.shape
    time_dim = network["time_embedding.1.weight"].shape[1]
    half = time_dim // 2
    freqs = torch.exp(torch.arange(half, dtype=torch.float32) * -(math.log(10000) / (half - 1)))
    angles = t.float()[:, None] * freqs[None, :]
    emb = torch.cat([angles.sin(), angles.cos()], dim=-1)
    emb = F.linear(emb, network["time_embedding.1.weight"], network["time_embedding.1.bias"])
    emb = F.linear(F.mish(emb), network["time_embedding.3.weight"], network["time_embedding.3.bias"])
    state = obs.reshape(batch, -1)
    for i in range(len([k for k in network if re.fullmatch(r"cond_mlp\.moduleList\.\d+\.linear_1\.weight", k)])):
        prefix = f"cond_mlp.moduleList.{i}.linear_1"
        state = act(F.linear(state, network[f"{prefix}.weight"], network[f"{prefix}.bias"]))
    h = torch.cat([x.reshape(batch, -1), emb, state], dim=-1)
    layers = sorted({int(k.split(".")[2]) for k in network if k.startswith("mlp_mean.layers.")})
    if layers:
        for i in layers:
            p = f"mlp_mean.layers.{i}"
            if f"{p}.l1.weight" in network:
                inner = F.linear(act(h), network[f"{p}.l1.weight"], network[f"{p}.l1.bias"])
                h = h + F.linear(act(inner), network[f"{p}.l2.weight"], network[f"{p}.l2.bias"])
            else:
                h = F.linear(h, network[f"{p}.weight"], network[f"{p}.bias"])
    else:
        plain = sorted({int(k.split(".")[2]) for k in network if k.startswith("mlp_mean.moduleList.")})
        for j, i in enumerate(plain):
            p = f"mlp_mean.moduleList.{i}.linear_1"
            h = F.linear(h, network[f"{p}.weight"], network[f"{p}.bias"])
            if j < len(plain) - 1:
                h = act(h)
    return h.view(batch, horizon, act_dim)


def _probe_inputs(config: DiffusionConfig) -> tuple[Tensor, Tensor, Tensor]:
    generator = torch.Generator().manual_seed(0)
    n = EPS_CHECK_SAMPLES
    x = torch.randn(n, config.horizon, config.act_dim, generator=generator)
    t = torch.randint(0, config.denoising_steps, (n,), generator=generator)
    obs = torch.rand(n, config.obs_dim, generator=generator) * 2 - 1
    return x, t, obs


# --- the command ---------------------------------------------------------------------------
def import_policy(
    weights: str | Path,
    normalization_file: str | Path,
    task: TaskSpec,
    output: str | Path,
    *,
    layout: str = "native",
    activation: str | None = None,
    denoising_steps: int = 20,
    denoised_clip: float = 1.0,
    provenance: dict[str, Any] | None = None,
) -> Imported:
    """Validate and convert a source policy, check its ε, write ``output``; the caller checks ``output`` is new."""
    if layout not in LAYOUTS:
        raise CheckpointError(f"unknown source layout {layout!r}; known: {', '.join(LAYOUTS)}")
    if denoising_steps < 1:
        raise CheckpointError(f"denoising steps must be >= 1, got {denoising_steps}")
    source, ignored = network_part(read_weights(weights))
    state = from_dppo(source) if layout == "dppo" else source
    activation = activation or str(task.pretrain.get("activation", DiffusionConfig.activation))
    config = infer_config(
        state, task, activation=activation, denoising_steps=denoising_steps, denoised_clip=denoised_clip
    )
    policy = DiffusionPolicy(config)
    try:
        policy.network.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"the weights do not fit the network their shapes imply: {exc}") from None
    normalization = read_normalization(normalization_file, task)

    x, t, obs = _probe_inputs(config)
    with torch.no_grad():
        eps = policy.network(x, t, obs)
        delta = None
        if layout == "dppo":
            delta = float((eps - dppo_epsilon(source, x, t, obs, config.activation)).abs().max())
            if not delta <= EPS_TOLERANCE:
                raise CheckpointError(
                    f"the converted network's ε differs from the source's by up to {delta:.3g} "
                    f"(tolerance {EPS_TOLERANCE}); nothing was written"
                )
    record = {
        "imported": {
            "layout": layout,
            "weights": Path(weights).name,
            "weights_sha256": file_sha256(weights),
            "normalization": Path(normalization_file).name,
            "normalization_sha256": file_sha256(normalization_file),
            "ignored_keys": ignored,
            "eps_max_delta": delta,
        },
        **(provenance or {}),
    }
    sha = save_policy(output, policy, normalization, record)
    written, written_norm, _ = read_policy_file(output)
    with torch.no_grad():
        same = torch.equal(written.network(x, t, obs), eps)
    if not same or any(
        not np.array_equal(a, b)
        for a, b in zip(written_norm.to_arrays().values(), normalization.to_arrays().values(), strict=True)
    ):
        raise CheckpointError(f"{output} does not read back as the policy that was written")
    return Imported(Path(output), sha, config, layout, ignored, delta)


def attribute_name(name: str) -> str:
    """The module attribute a plugin exposes a checkpoint under (``hopper-dppo`` → ``HOPPER_DPPO``)."""
    return re.sub(r"\W", "_", name.upper())
