"""An adpo_bench task plugin: Gymnasium's Pendulum-v1 with its own demonstrations and a pre-trained checkpoint."""

from __future__ import annotations

from pathlib import Path

from adpo_bench.specs import CheckpointSpec
from adpo_bench_pendulum.task import DATASET_ID, PENDULUM

HERE = Path(__file__).resolve().parent

# made by (see README.md): python -m adpo_bench_pendulum.demos && adpo-bench pretrain pendulum --output ...
PENDULUM_MEDIUM_BC = CheckpointSpec(
    name="pendulum-medium-bc",
    task="pendulum",
    path=HERE / "pendulum-medium-bc.safetensors",
    sha256="7a226584e74cbbfd2bf58053e27793e01c421d31b05288dd3a8c7610446ff271",
    dataset=DATASET_ID,
    rebuild="python -m adpo_bench_pendulum.demos && adpo-bench pretrain pendulum "
    "--output plugins/adpo-bench-pendulum/src/adpo_bench_pendulum/pendulum-medium-bc.safetensors",
)

__all__ = ["PENDULUM", "PENDULUM_MEDIUM_BC"]
