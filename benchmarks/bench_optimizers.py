"""One optimizer step on the reference's 0.55 M-parameter Hopper ε-network: ADAPG against AdamW.

Run: ``pytest benchmarks/bench_optimizers.py --benchmark-group-by=group`` (one table, the
ratios side by side). Gradients are fixed random tensors; only the step is timed.
"""

from __future__ import annotations

import pytest
import torch

from adpo_bench.optimizers import ADAPG, adamw
from adpo_bench.policy.networks import DiffusionMLP

OPTIMIZERS = {
    "adamw-fused": lambda ps: adamw(ps, lr=1e-4, weight_decay=0.0),
    "adamw-foreach": lambda ps: torch.optim.AdamW(ps, lr=1e-4, weight_decay=0.0, foreach=True),
    "adapg-omega1.0": lambda ps: ADAPG(ps, lr=1e-4, omega=1.0),
    "adapg-omega1.2": lambda ps: ADAPG(ps, lr=1e-4, omega=1.2),
    "adapg-bias-corrected": lambda ps: ADAPG(ps, lr=1e-4, omega=1.2, bias_correction=True),
}


@pytest.mark.benchmark(group="optimizer-step-0.55M")
@pytest.mark.parametrize("name", list(OPTIMIZERS))
def test_optimizer_step(benchmark, name):
    torch.set_num_threads(1)
    torch.manual_seed(0)
    net = DiffusionMLP(obs_dim=11, act_dim=3, horizon=4, mlp_dims=(512, 512, 512), time_dim=16, act="relu")
    params = list(net.parameters())
    for p in params:
        p.grad = torch.randn_like(p) * 1e-2
    optimizer = OPTIMIZERS[name](params)
    with torch.no_grad():
        benchmark.pedantic(optimizer.step, rounds=200, warmup_rounds=20, iterations=1)
