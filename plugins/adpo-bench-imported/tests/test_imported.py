"""The imported checkpoint: the shipped file holds exactly what `adpo-bench checkpoint import` makes of the source
weights in the DPPO reference's layout, and it passes the checkpoint contract and acts sensibly on reach."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import torch
from adpo_bench_imported import REACH_DPPO_IMPORT
from safetensors import safe_open
from safetensors.torch import load_file

from adpo_bench import conformance, registry
from adpo_bench.cli import main
from adpo_bench.fileio import file_sha256
from adpo_bench.harness.evaluate import evaluate_checkpoint

PLUGIN = Path(__file__).resolve().parents[1]


def test_source_is_a_dppo_reference_checkpoint():
    state = torch.load(PLUGIN / "source" / "state_reach.pt", weights_only=True)
    assert set(state) == {"epoch", "model", "ema"}
    assert "network.mlp_mean.layers.1.l1.weight" in state["ema"] and "network.time_embedding.1.weight" in state["ema"]


def test_reimporting_the_source_gives_the_pinned_file(tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.chdir(PLUGIN)  # the command as the README runs it, from the plugin's folder
    out = tmp_path / "again.safetensors"
    args = ["checkpoint", "import", "source/state_reach.pt", "--task", "reach", "--normalization"]
    args += ["source/normalization.npz", "--name", "reach-dppo-import", "--from", "dppo", "--activation", "relu"]
    args += ["--dataset", REACH_DPPO_IMPORT.dataset, "--output", os.fspath(out)]
    assert main(args) == 0
    assert "max |Δ| 0" in capsys.readouterr().out
    assert file_sha256(REACH_DPPO_IMPORT.path) == REACH_DPPO_IMPORT.sha256
    # safetensors writes its header's metadata in a random order, so compare what the files hold, not their bytes
    again, shipped = load_file(out), load_file(REACH_DPPO_IMPORT.path)
    assert again.keys() == shipped.keys() and all(torch.equal(again[k], shipped[k]) for k in again)
    assert _metadata(out) == _metadata(REACH_DPPO_IMPORT.path)


def _metadata(path: Path) -> dict[str, object]:
    with safe_open(os.fspath(path), framework="pt") as fh:
        return {k: json.loads(v) if k != "format" else v for k, v in (fh.metadata() or {}).items()}


def test_the_checkpoint_is_registered_passes_its_contract_and_acts_sensibly():
    assert registry.checkpoints.distribution("reach-dppo-import") == "adpo-bench-imported"
    result = conformance.check("checkpoints", "reach-dppo-import")
    assert result.status == conformance.OK, result.line()
    score = evaluate_checkpoint("reach-dppo-import", episodes=32)["normalized_score"]
    assert score is not None and 0.3 < score < 0.9  # a medium policy: far above random (0), below optimal (1)
