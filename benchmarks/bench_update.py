"""DPPO's update at the study's scale against a bare loop of the same network work, and 1 against 2
torch threads for the update and the sampler.

The `paper` suite's Hopper DPPO cell (40 envs × 500 chunk steps, batch 5,000, 5 epochs, the last
10 of K = 20 denoising steps fine-tuned), built by the harness's CellRunner. The update runs on a
synthetic rollout of the same shapes (random observations, rewards and recorded chains), which
costs what a real one does: nothing in the update depends on the values but the KL early stop,
which a fresh policy never reaches. Groups, each at 1 and 2 threads:

* ``update-prepare``: DPPO's pass before its minibatches (values, old log-probabilities, GAE; the
  update with ``update_epochs = 0``) against ``bare``: the same networks' no-grad forward passes
  over the same rows and nothing else.
* ``update-full``: the whole update against ``bare``: the bare passes, then per minibatch one
  forward of the fine-tuned ε-network over 5,000 × 10 rows and of the critic over 5,000, a plain
  squared loss, backward, and a fused AdamW step for each. (minibatches = full − prepare.)
* ``sampler``: one rollout step's denoising chain for the 40 envs (DPPO's ``act``).
* ``bare-bf16``: the bare loop under bfloat16 autocast, what the update's network work would cost at
  lower precision (not a setting of the project: it would change the results, so it only says what
  would reach a faster update on a CPU with bfloat16 matrix units).
* ``matmul``: the machine's rate for the update's largest matmul (50,000 × 512 by 512 × 512) in
  float32, the ceiling of what the update's network work can reach, and in bfloat16;
  ``extra_info["gflop"]`` of the update tests is their network work in GFLOP (a linear layer's
  forward 2·rows·weights, backward twice that), so that GFLOP/s of each phase can be set against it.

    pytest benchmarks/bench_update.py --benchmark-group-by=group --benchmark-columns=min,mean,rounds
    ADPO_BENCH_SCALE=small pytest benchmarks/bench_update.py   # the same at a check's size
    ADPO_BENCH_DEVICE=cuda pytest benchmarks/bench_update.py   # on a GPU (the thread count then matters little)
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Iterator

import pytest
import torch
from paper_cells import DEVICE, cell_runner, paper_cell

from adpo_bench.algorithms.base import Transition
from adpo_bench.algorithms.dppo import DPPO
from adpo_bench.harness.run_cell import CellRunner
from adpo_bench.optimizers import adamw

THREADS = [1, 2]


@pytest.fixture(scope="module")
def runner(tmp_path_factory: pytest.TempPathFactory) -> Iterator[CellRunner]:
    built = cell_runner(paper_cell("dppo"), tmp_path_factory.mktemp("update"))
    yield built
    built.close()


@pytest.fixture
def threads(request: pytest.FixtureRequest) -> Iterator[int]:
    before = torch.get_num_threads()
    torch.set_num_threads(request.param)
    yield request.param
    torch.set_num_threads(before)


def synthetic_rollout(algo: DPPO, seed: int = 0) -> list[Transition]:
    """One rollout's transitions with the shapes DPPO records, filled with random numbers."""
    ctx, k = algo.ctx, algo.config.ft_denoising_steps
    task, n = ctx.task, ctx.n_envs
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(ctx.n_steps + 1, n, task.obs_dim, generator=g).to(ctx.device)
    no = torch.zeros(n, dtype=torch.bool, device=ctx.device)
    steps = []
    for t in range(ctx.n_steps):
        chains = torch.randn(n, k + 1, task.act_steps, task.act_dim, generator=g).to(ctx.device)
        reward = torch.randn(n, generator=g).to(ctx.device)
        steps.append(Transition(obs[t], chains[:, -1], reward, no, no, obs[t + 1], {"chains": chains}, obs[t + 1]))
    return steps


def run_update(algo: DPPO, epochs: int | None = None) -> Callable[[], tuple[tuple[int], dict[str, object]]]:
    """``algo.update`` on a fresh synthetic rollout each round (the rollout is made outside the timing)."""
    config = algo.config if epochs is None else dataclasses.replace(algo.config, update_epochs=epochs)

    def setup() -> tuple[tuple[int], dict[str, object]]:
        algo.config = config
        algo._rollout = synthetic_rollout(algo)
        return (0,), {}

    return setup


def bare_prepare(algo: DPPO, rows: dict[str, torch.Tensor]) -> None:
    bs, k = algo.config.logprob_batch_size, algo.config.ft_denoising_steps
    with torch.no_grad():
        for obs in (rows["obs"], rows["next_obs"]):
            for start in range(0, len(obs), bs):
                algo.critic(obs[start : start + bs])
        for start in range(0, len(rows["x"]), bs * k):
            end = start + bs * k
            algo.actor_ft(rows["x"][start:end], rows["t"][start:end], rows["obs_x"][start:end])
    synchronize(algo.device)


def bare_rows(algo: DPPO) -> dict[str, torch.Tensor]:
    """The inputs DPPO's networks see in an update, laid out in advance."""
    ctx, k = algo.ctx, algo.config.ft_denoising_steps
    total = ctx.n_envs * ctx.n_steps
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(total, ctx.task.obs_dim, generator=g)
    rows = {
        "obs": obs,
        "next_obs": torch.randn(total, ctx.task.obs_dim, generator=g),
        "x": torch.randn(total * k, ctx.task.act_steps, ctx.task.act_dim, generator=g),
        "t": torch.arange(k - 1, -1, -1).repeat(total),
        "obs_x": obs.repeat_interleave(k, dim=0),
    }
    return {key: value.to(ctx.device) for key, value in rows.items()}


def bare_update(algo: DPPO, rows: dict[str, torch.Tensor]) -> Callable[[], None]:
    cfg, k = algo.config, algo.config.ft_denoising_steps
    actor_opt = adamw(algo.actor_ft.parameters(), lr=1e-4, weight_decay=0.0)
    critic_opt = adamw(algo.critic.parameters(), lr=1e-3, weight_decay=0.0)
    total = len(rows["obs"])
    batch = min(cfg.batch_size, total)
    minibatches = cfg.update_epochs * (total // batch)

    def run() -> None:
        bare_prepare(algo, rows)
        for i in range(minibatches):
            start = (i * batch) % (total - batch + 1)
            rx = slice(start * k, (start + batch) * k)
            eps = algo.actor_ft(rows["x"][rx], rows["t"][rx], rows["obs_x"][rx])
            value = algo.critic(rows["obs"][start : start + batch])
            loss = eps.square().mean() + value.square().mean()
            actor_opt.zero_grad(set_to_none=True)
            critic_opt.zero_grad(set_to_none=True)
            loss.backward()
            actor_opt.step()
            critic_opt.step()
        synchronize(algo.device)

    return run


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


@pytest.mark.parametrize("threads", THREADS, indirect=True)
@pytest.mark.parametrize("work", ["dppo", "bare", "bare-bf16"])
@pytest.mark.parametrize("phase", ["update-prepare", "update-full"])
def test_update(benchmark, runner: CellRunner, threads: int, work: str, phase: str):
    algo = runner.algo
    assert isinstance(algo, DPPO)
    benchmark.group = f"{phase}-{threads}-threads"
    epochs = 0 if phase == "update-prepare" else None
    benchmark.extra_info["gflop"] = network_gflop(algo, with_minibatches=epochs is None)
    if work == "dppo":
        config = algo.config
        try:
            benchmark.pedantic(algo.update, setup=run_update(algo, epochs), rounds=3)
        finally:
            algo.config = config
    else:
        rows = bare_rows(algo)
        work_fn = functools.partial(bare_prepare, algo, rows) if epochs == 0 else bare_update(algo, rows)
        dtype = torch.bfloat16 if work == "bare-bf16" else None
        benchmark.pedantic(autocast(work_fn, algo.device, dtype), rounds=3, warmup_rounds=1)


def autocast(work: Callable[[], None], device: torch.device, dtype: torch.dtype | None) -> Callable[[], None]:
    """``work`` under autocast to ``dtype`` (None: unchanged)."""
    if dtype is None:
        return work

    def run() -> None:
        with torch.autocast(device.type, dtype=dtype):
            work()

    return run


def linear_weights(module: torch.nn.Module) -> int:
    return sum(m.weight.numel() for m in module.modules() if isinstance(m, torch.nn.Linear))


def network_gflop(algo: DPPO, with_minibatches: bool) -> float:
    """The update's network work: forward passes before the minibatches, then forward and backward per minibatch."""
    cfg, ctx = algo.config, algo.ctx
    total, k = ctx.n_envs * ctx.n_steps, cfg.ft_denoising_steps
    actor, critic = linear_weights(algo.actor_ft), linear_weights(algo.critic)
    flop = 2 * (2 * total * critic + total * k * actor)
    if with_minibatches:
        batch = min(cfg.batch_size, total)
        flop += cfg.update_epochs * (total // batch) * 6 * (batch * k * actor + batch * critic)
    return flop / 1e9


@pytest.mark.parametrize("threads", THREADS, indirect=True)
@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_matmul(benchmark, threads: int, dtype: str):
    benchmark.group = "matmul"
    device = torch.device(DEVICE)
    kind = getattr(torch, dtype)
    a, b = torch.randn(50_000, 512, device=device, dtype=kind), torch.randn(512, 512, device=device, dtype=kind)

    def multiply() -> None:
        torch.mm(a, b)
        synchronize(device)

    benchmark.pedantic(multiply, rounds=20, warmup_rounds=2)
    benchmark.extra_info["gflop"] = 2 * 50_000 * 512 * 512 / 1e9


@pytest.mark.parametrize("threads", THREADS, indirect=True)
def test_sampler(benchmark, runner: CellRunner, threads: int):
    algo = runner.algo
    benchmark.group = "sampler"
    obs = torch.zeros(algo.ctx.n_envs, algo.ctx.task.obs_dim, device=algo.device)
    benchmark.pedantic(lambda: algo.act(obs, deterministic=False)[0].cpu(), rounds=20, warmup_rounds=2)
