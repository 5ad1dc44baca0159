"""One optimizer step, ADAPG against AdamW, on the reference's Hopper networks: the 0.55 M-parameter
ε-network (the actor) and the 0.28 M-parameter clipped double-Q critic of DIPO, QSM and DQL.

Run: ``pytest benchmarks/bench_optimizers.py --benchmark-group-by=group`` (one table per network,
the optimizers side by side, ratios against the fastest). Gradients are fixed random tensors; only
the step is timed, on one torch thread. ADAPG's first step compiles its kernel (seconds); it falls
in the warm-up rounds, and inductor compiles in this process so that no pool of compile workers
starts up beside the timed rounds. ``adapg-fused-*`` use that kernel (``fused=True``); ``adapg-foreach``
is ADAPG's default (``fused=False``, the same on every machine).
On a machine busy with other jobs, read the Min column: the rounds of one test run back to back.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch
import torch._inductor.config
from torch import nn

from adpo_bench.optimizers import ADAPG, adamw
from adpo_bench.policy.networks import DiffusionMLP, DoubleQCritic

torch._inductor.config.compile_threads = 1

OBS_DIM, ACT_DIM, HORIZON = 11, 3, 4  # Hopper, action chunks of 4

NETWORKS: dict[str, Callable[[], nn.Module]] = {
    "actor-0.55M": lambda: DiffusionMLP(
        obs_dim=OBS_DIM, act_dim=ACT_DIM, horizon=HORIZON, mlp_dims=(512, 512, 512), time_dim=16, act="relu"
    ),
    "critic-0.28M": lambda: DoubleQCritic(OBS_DIM, ACT_DIM, HORIZON, hidden=(256, 256, 256)),
}

OPTIMIZERS: dict[str, Callable[[list[nn.Parameter]], torch.optim.Optimizer]] = {
    "adamw-fused": lambda ps: adamw(ps, lr=1e-4, weight_decay=0.0),
    "adamw-foreach": lambda ps: torch.optim.AdamW(ps, lr=1e-4, weight_decay=0.0, foreach=True),
    "adapg-fused-omega1.0": lambda ps: ADAPG(ps, lr=1e-4, omega=1.0, fused=True),
    "adapg-fused-omega1.2": lambda ps: ADAPG(ps, lr=1e-4, omega=1.2, fused=True),
    "adapg-fused-bias-corrected": lambda ps: ADAPG(ps, lr=1e-4, omega=1.2, bias_correction=True, fused=True),
    "adapg-foreach-omega1.2": lambda ps: ADAPG(ps, lr=1e-4, omega=1.2, fused=False),
}


@pytest.mark.parametrize("network", list(NETWORKS))
@pytest.mark.parametrize("name", list(OPTIMIZERS))
def test_optimizer_step(benchmark, network, name):
    torch.set_num_threads(1)
    torch.manual_seed(0)
    params = list(NETWORKS[network]().parameters())
    for p in params:
        p.grad = torch.randn_like(p) * 1e-2
    optimizer = OPTIMIZERS[name](params)
    benchmark.group = f"optimizer-step-{network}"
    with torch.no_grad():
        benchmark.pedantic(optimizer.step, rounds=1000, warmup_rounds=20, iterations=1)
