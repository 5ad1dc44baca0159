"""`adpo-bench checkpoint import` on DPPO-reference-layout weights built here, and `evaluate --protocol dppo`."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from adpo_bench import conformance, registry
from adpo_bench.checkpoints.io import read_policy_file
from adpo_bench.cli import main
from adpo_bench.fileio import file_sha256
from adpo_bench.harness.evaluate import PolicyActor, evaluate_checkpoint, windowed_episodes
from adpo_bench.specs import CheckpointSpec

HOPPER_OBS, HOPPER_ACT, CHUNK = 11, 3, 4


class ReferenceTimeEmbedding(nn.Module):
    """The sinusoidal embedding of the DPPO reference (Diffuser's), written out for this test."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(torch.arange(half) * -(math.log(10000) / (half - 1)))
        angles = t.float()[:, None] * freqs[None, :]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


class ReferenceBlock(nn.Module):
    def __init__(self, width: int) -> None:
        super().__init__()
        self.l1, self.l2 = nn.Linear(width, width), nn.Linear(width, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.l2(torch.relu(self.l1(torch.relu(x))))


class ReferenceLayer(nn.Module):
    """One entry of the reference MLP's ``moduleList``: ``linear_1`` then its activation."""

    def __init__(self, i: int, o: int, activate: bool) -> None:
        super().__init__()
        self.linear_1 = nn.Linear(i, o)
        self.activate = activate

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.linear_1(x)
        return torch.relu(y) if self.activate else y


class ReferenceDiffusionMLP(nn.Module):
    """The DPPO reference's ε-network with its module names: ``time_embedding``, ``cond_mlp.moduleList``,
    ``mlp_mean.layers`` (residual) or ``mlp_mean.moduleList`` (plain); ReLU as its gym configs."""

    def __init__(self, obs: int, act: int, width: int, time_dim: int, residual: bool, cond: tuple[int, ...] = ()):
        super().__init__()
        self.act, self.residual = act, residual
        self.time_embedding = nn.Sequential(
            ReferenceTimeEmbedding(time_dim),
            nn.Linear(time_dim, 2 * time_dim),
            nn.Mish(),
            nn.Linear(2 * time_dim, time_dim),
        )
        dims = [obs, *cond]
        if cond:
            self.cond_mlp = nn.Module()
            self.cond_mlp.moduleList = nn.ModuleList(
                ReferenceLayer(a, b, True) for a, b in zip(dims[:-1], dims[1:], strict=True)
            )
        in_dim = act * CHUNK + time_dim + dims[-1]
        self.mlp_mean = nn.Module()
        if residual:
            self.mlp_mean.layers = nn.ModuleList(
                [nn.Linear(in_dim, width), ReferenceBlock(width), nn.Linear(width, act * CHUNK)]
            )
        else:
            widths = [in_dim, width, width, act * CHUNK]
            self.mlp_mean.moduleList = nn.ModuleList(
                ReferenceLayer(a, b, i < 2) for i, (a, b) in enumerate(zip(widths[:-1], widths[1:], strict=True))
            )

    def forward(self, x: torch.Tensor, t: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        state = obs
        if hasattr(self, "cond_mlp"):
            for layer in self.cond_mlp.moduleList:
                state = layer(state)
        h = torch.cat([x.reshape(len(x), -1), self.time_embedding(t), state], dim=-1)
        for layer in self.mlp_mean.layers if self.residual else self.mlp_mean.moduleList:
            h = layer(h)
        return h.view(len(x), CHUNK, self.act)


def _reference_checkpoint(folder: Path, *, residual: bool = True, cond: tuple[int, ...] = (), obs: int = HOPPER_OBS):
    """A DPPO-style pre-training checkpoint ({epoch, model, ema} of `network.*`) and its normalization.npz."""
    torch.manual_seed(3)
    network = ReferenceDiffusionMLP(obs, HOPPER_ACT, 64, 16, residual, cond)
    ema = {f"network.{k}": v.clone() for k, v in network.state_dict().items()}
    model = {k: v + 0.01 for k, v in ema.items()}  # the raw weights differ from the EMA ones the import takes
    weights = folder / "state_3000.pt"
    torch.save({"epoch": 3000, "model": model, "ema": ema}, weights)
    rng = np.random.default_rng(0)
    low = -rng.uniform(1, 3, obs)
    norm = folder / "normalization.npz"
    np.savez(
        norm,
        obs_min=low,
        obs_max=low + rng.uniform(1, 4, obs),
        action_min=-np.ones(HOPPER_ACT),
        action_max=np.ones(HOPPER_ACT),
    )
    return network, weights, norm


def _import(weights: Path, norm: Path, out: Path, *extra: str, task: str = "hopper") -> list[str]:
    return ["checkpoint", "import", str(weights), "--task", task, "--normalization", str(norm), "--name", "hopper-dppo",
            "--from", "dppo", "--output", str(out), *extra]  # fmt: skip


@pytest.mark.parametrize("residual,cond", [(True, ()), (False, (32, 8))], ids=["residual", "plain-with-cond-mlp"])
def test_dppo_reference_weights_import_with_the_same_epsilon(tmp_path: Path, capsys, residual: bool, cond: tuple):
    network, weights, norm = _reference_checkpoint(tmp_path, residual=residual, cond=cond)
    out = tmp_path / "hopper-dppo.safetensors"
    assert main(_import(weights, norm, out)) == 0
    printed = capsys.readouterr().out
    sha = file_sha256(out)
    assert f"{out}: sha256 {sha}" in printed
    assert 'hopper-dppo = "your_package:HOPPER_DPPO"' in printed and f"sha256={sha!r}" in printed
    assert re.search(r"ε check against the dppo source's own forward pass: max \|Δ\| ", printed)

    policy, normalization, provenance = read_policy_file(out)
    assert policy.config.residual is residual and policy.config.cond_mlp_dims == cond
    generator = torch.Generator().manual_seed(1)
    x = torch.randn(32, CHUNK, HOPPER_ACT, generator=generator)
    t = torch.randint(0, 20, (32,), generator=generator)
    obs = torch.rand(32, HOPPER_OBS, generator=generator) * 2 - 1
    with torch.no_grad():
        assert torch.allclose(policy.network(x, t, obs), network(x, t, obs), atol=1e-6)  # the EMA weights, not model's
    source = np.load(norm)
    np.testing.assert_array_equal(normalization.obs_min, source["obs_min"])
    np.testing.assert_array_equal(normalization.act_max, source["action_max"])
    assert provenance["imported"]["weights_sha256"] == file_sha256(weights) and provenance["task"] == "hopper"

    # registered as the printed line says, it passes the checkpoint contract and loads for its task
    spec = CheckpointSpec("hopper-dppo", "hopper", out, sha, "unknown (imported)", "adpo-bench checkpoint import …")
    registry.checkpoints.register("hopper-dppo", spec)
    try:
        assert conformance.check("checkpoints", "hopper-dppo").status == conformance.OK
    finally:
        registry.checkpoints.unregister("hopper-dppo")


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("adpo-bench: error: "), err
    return err[0]


def test_import_refuses_wrong_dims_missing_bounds_unknown_keys_and_existing_files(tmp_path: Path, capsys):
    _, weights, norm = _reference_checkpoint(tmp_path)
    out = tmp_path / "out.safetensors"
    assert main(_import(weights, norm, out, task="walker2d")) == 2
    assert "the network takes 39 inputs, but task 'walker2d' gives 6·2 actions + 16 time features + 17" in _error(
        capsys
    )
    assert not out.exists()

    np.savez(tmp_path / "half.npz", obs_min=np.zeros(HOPPER_OBS), obs_max=np.ones(HOPPER_OBS))
    assert main(_import(weights, tmp_path / "half.npz", out)) == 2
    assert "lacks action_min or act_min" in _error(capsys)
    np.savez(tmp_path / "short.npz", obs_min=np.zeros(3), obs_max=np.ones(3), act_min=-np.ones(3), act_max=np.ones(3))
    assert main(_import(weights, tmp_path / "short.npz", out)) == 2
    assert "has 3 values" in _error(capsys) and not out.exists()

    state = torch.load(weights, weights_only=True)
    state["ema"]["network.mlp_mean.layers.1.norm1.weight"] = torch.ones(64)
    torch.save(state, tmp_path / "layernorm.pt")
    assert main(_import(tmp_path / "layernorm.pt", norm, out)) == 2
    assert "network.mlp_mean.layers.1.norm1.weight is not part of the DPPO DiffusionMLP" in _error(capsys)

    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    assert main(_import(tmp_path / "junk.pt", norm, out)) == 2
    assert "is unreadable" in _error(capsys)

    out.write_bytes(b"mine")
    assert main(_import(weights, norm, out)) == 2
    assert "exists; pass --force" in _error(capsys) and out.read_bytes() == b"mine"
    assert main(_import(weights, norm, out, "--force")) == 0
    assert main([*_import(weights, norm, out), "--name", "../escape"]) == 2
    assert "not a valid name" in _error(capsys)


def test_import_names_the_task_dims_it_cannot_meet(tmp_path: Path, capsys):
    _, weights, norm = _reference_checkpoint(tmp_path, obs=17)  # a walker2d-sized observation, hopper-sized actions
    assert main(_import(weights, norm, tmp_path / "o.safetensors")) == 2
    assert "the network takes 45 inputs, but task 'hopper' gives 3·4 actions + 16 time features + 11" in _error(capsys)


def test_project_layout_imports_without_renaming(tmp_path: Path, capsys):
    """A state dict in the project's own names (e.g. exported from another adpo_bench) round-trips."""
    policy, normalization, _ = read_policy_file(registry.checkpoints.get("reach-medium-bc").path)
    torch.save({f"network.{k}": v for k, v in policy.network.state_dict().items()}, tmp_path / "w.pt")
    np.savez(tmp_path / "n.npz", **normalization.to_arrays())
    out = tmp_path / "reach-copy.safetensors"
    args = [
        "checkpoint",
        "import",
        str(tmp_path / "w.pt"),
        "--task",
        "reach",
        "--normalization",
        str(tmp_path / "n.npz"),
    ]
    assert main([*args, "--name", "reach-copy", "--output", str(out)]) == 0
    assert "no source forward pass for this layout" in capsys.readouterr().out
    copied, _, _ = read_policy_file(out)
    assert copied.config == policy.config
    for key, value in policy.network.state_dict().items():
        assert torch.equal(copied.network.state_dict()[key], value)


# --- evaluate --protocol dppo --------------------------------------------------------------
def test_dppo_protocol_averages_the_episodes_that_finish_inside_its_window():
    spec = registry.checkpoints.get("reach-medium-bc")
    task = registry.tasks.get("reach")
    policy, normalization, _ = read_policy_file(spec.path)
    # reach episodes are 10 chunks long: a 25-chunk window finishes 2 per env and drops the third
    torch.manual_seed(5)
    stats = windowed_episodes(PolicyActor(policy), task, normalization, n_envs=6, window=25, seed=5)
    assert len(stats.returns) == 12 and set(stats.lengths) == {40}
    ours = evaluate_checkpoint("reach-medium-bc", episodes=6, seed=5)
    # the first episode of every env is the project's one-episode-per-env evaluation, step for step
    assert np.isclose(np.mean(stats.returns[:6]), ours["return_mean"], rtol=0, atol=1e-9)
    result = evaluate_checkpoint("reach-medium-bc", seed=5, protocol="dppo", n_envs=6, window=25)
    assert result["episodes"] == 12 and result["protocol"] == "dppo" and result["window"] == 25
    assert np.isclose(result["return_mean"], np.mean(stats.returns))
    assert evaluate_checkpoint("reach-medium-bc", seed=5, protocol="dppo", n_envs=2, window=5)["return_mean"] is None


def test_evaluate_protocol_options(capsys):
    assert main(["evaluate", "reach-medium-bc", "--protocol", "dppo", "--envs", "4", "--window", "12"]) == 0
    assert "over 4 episodes" in capsys.readouterr().out
    assert main(["evaluate", "reach-medium-bc", "--protocol", "dppo", "--episodes", "5"]) == 2
    assert "--episodes is for the default protocol" in _error(capsys)
    assert main(["evaluate", "reach-medium-bc", "--protocol", "dppo", "--envs", "2", "--window", "3"]) == 1
    assert "no episode finished" in capsys.readouterr().out
