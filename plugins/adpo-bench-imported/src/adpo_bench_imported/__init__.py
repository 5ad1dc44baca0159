"""An adpo_bench checkpoint plugin: a diffusion policy trained elsewhere (DPPO reference layout), imported."""

from __future__ import annotations

from pathlib import Path

from adpo_bench.specs import CheckpointSpec

HERE = Path(__file__).resolve().parent

# pasted from the output of (README.md):
# adpo-bench checkpoint import source/state_reach.pt --task reach --normalization source/normalization.npz \
#     --name reach-dppo-import --from dppo --activation relu --dataset "..." --output src/adpo_bench_imported/...
REACH_DPPO_IMPORT = CheckpointSpec(
    name="reach-dppo-import",
    task="reach",
    path=HERE / "reach-dppo-import.safetensors",
    sha256="1fd7a2dfce8a1c7774d1fcf389380dd514e113c9bb9dad11b00c29ddd09ec728",
    dataset="reach medium demonstrations, trained by make_source.py",
    rebuild="adpo-bench checkpoint import source/state_reach.pt --task reach --normalization source/normalization.npz "
    "--name reach-dppo-import --from dppo --denoising-steps 20 --activation relu",
)

__all__ = ["REACH_DPPO_IMPORT"]
