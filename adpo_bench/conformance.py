"""``adpo-bench check``: the contract tests for any registered item, built-in or plugin.

Each check builds the item and uses it the way the harness will, on budgets of seconds:

* **optimizer**: built over a small module with the harness's ``lr``, three steps move the
  parameters, a step at lr 0 moves none (the harness and schedulers set lr in the param group),
  and ``state_dict()`` round-trips exactly: a twin loaded from it holds the same state and takes
  bit-identical steps.
* **algorithm**: the contract's cheap part (:mod:`adpo_bench.contracts`), then on the fast built-in
  ``reach`` task with a small diffusion policy, driven as the harness drives it: ``act`` gives chunks
  of the task's shape in [-1, 1] (exploring and evaluating), an iteration of ``observe`` and
  ``update`` (at iteration 0 and, after a resume, at the budget's last iteration, past any critic
  warm-up) gives finite metrics, and its ``state_dict()`` survives
  ``torch.save``/``torch.load(weights_only=True)`` and resumes exactly: a twin loaded from it acts and
  updates bit-identically.
* **task**: ``make_env`` gives a :class:`~adpo_bench.tasks.base.ChunkedVectorEnv` with the declared
  dims and chunking and the ``info`` keys of the contract, every episode ends within
  ``max_episode_steps`` (evaluation relies on it), two envs from one seed step identically, and
  where the env saves its state, a restored env continues exactly. A task whose ``missing()`` gives
  a reason is skipped with it.
* **checkpoint**: its file's sha256, dims and task match the spec, and its ε-network predicts
  finite values of the right shape.
* **executor**: it runs one tiny cell (DPPO on ``reach``, two iterations) in a temporary store and
  reports it done exactly once.
"""

from __future__ import annotations

import copy
import difflib
import inspect
import io
import math
import random
import tempfile
import time
import tomllib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from adpo_bench import contracts, registry
from adpo_bench.registry import RegistryError

OK, FAILED, SKIPPED = "ok", "FAILED", "skipped"
# cheapest first, so that a run over everything reports the quick verdicts before the slow ones
KINDS = ("optimizers", "checkpoints", "algorithms", "tasks", "executors")
LABELS = {
    "optimizers": "optimizer",
    "checkpoints": "checkpoint",
    "algorithms": "algorithm",
    "tasks": "task",
    "executors": "executor",
}
PROBE_LR = 1e-2
ALGORITHM_TASK = "reach"
ALGORITHM_BUDGET = {"n_envs": 4, "n_steps": 5, "n_iterations": 10}
TASK_ENVS = 2
REPRODUCIBLE_STEPS = 4
RESTORE_STEPS = 3
TWIN_SEED = 98765


class Failure(Exception):
    """The item breaks its contract; the message says how."""


class Skip(Exception):
    """The item cannot be checked here (an optional dependency is missing); the message says why."""


@dataclass(frozen=True)
class Result:
    kind: str
    name: str
    status: str
    reason: str = ""
    seconds: float = 0.0
    distribution: str = ""

    @property
    def failed(self) -> bool:
        return self.status == FAILED

    def line(self) -> str:
        head = f"{LABELS[self.kind]} {self.name} ({self.distribution})"
        if self.status == OK:
            return f"{head}: ok ({self.seconds:.1f} s)"
        return f"{head}: {self.status}: {self.reason}"


# --- shared helpers ------------------------------------------------------------------------
def _seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed)
    random.seed(seed)


def _difference(a: Any, b: Any, where: str = "") -> str | None:
    """Where two nested states (dicts, lists, tensors, arrays, numbers) differ, or None if they are equal."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return f"{where or 'the state'} has keys {sorted(map(str, set(a) ^ set(b)))} on one side only"
        for key in a:
            found = _difference(a[key], b[key], f"{where}.{key}" if where else str(key))
            if found:
                return found
        return None
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        if len(a) != len(b):
            return f"{where} has {len(a)} vs {len(b)} entries"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            found = _difference(x, y, f"{where}[{i}]")
            if found:
                return found
        return None
    if isinstance(a, Tensor) or isinstance(b, Tensor):
        if not (isinstance(a, Tensor) and isinstance(b, Tensor)):
            return f"{where} is a tensor on one side only"
        if a.shape != b.shape or a.dtype != b.dtype:
            return f"{where} is {tuple(a.shape)} {a.dtype} vs {tuple(b.shape)} {b.dtype}"
        if not _same_tensor(a, b):
            delta = (a.double() - b.double()).abs().max().item() if a.numel() else 0.0
            return f"{where} differs (max |Δ| {delta:.3g})"
        return None
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not np.array_equal(np.asarray(a), np.asarray(b)):
            return f"{where} differs"
        return None
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return None
    if a != b:
        return f"{where} is {a!r} vs {b!r}"
    return None


def _same_tensor(a: Tensor, b: Tensor) -> bool:
    """Bit-equal values, NaN matching NaN."""
    if torch.equal(a, b):
        return True
    if not a.is_floating_point():
        return False
    nan = a.isnan()
    return torch.equal(nan, b.isnan()) and torch.equal(a[~nan], b[~nan])


def _finite_metrics(metrics: Any, where: str) -> dict[str, float]:
    if not isinstance(metrics, dict):
        raise Failure(f"{where} returned {type(metrics).__name__}, not a dict of metrics")
    out = {}
    for key, value in metrics.items():
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise Failure(f"{where}: metric {key!r} is {value!r}, not a number") from None
        if not math.isfinite(number):
            raise Failure(f"{where}: metric {key!r} is {number}")
        out[str(key)] = number
    return out


# --- optimizers ----------------------------------------------------------------------------
def _probe_module() -> nn.Module:
    torch.manual_seed(0)
    return nn.Sequential(nn.Linear(3, 4), nn.Tanh(), nn.Linear(4, 2))


def _probe_loss(module: nn.Module) -> Tensor:
    generator = torch.Generator().manual_seed(1)
    x = torch.randn(8, 3, generator=generator)
    y = torch.randn(8, 2, generator=generator)
    return ((module(x) - y) ** 2).mean()


def _steps(optimizer: torch.optim.Optimizer, module: nn.Module, n: int) -> None:
    for _ in range(n):
        optimizer.zero_grad(set_to_none=True)
        _probe_loss(module).backward()
        optimizer.step()


def _parameters(module: nn.Module) -> list[Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def check_optimizer(name: str, factory: Callable[..., Any]) -> None:
    module = _probe_module()
    twin = copy.deepcopy(module)
    optimizer = factory(module.parameters(), lr=PROBE_LR)
    if not isinstance(optimizer, torch.optim.Optimizer):
        raise Failure(f"the factory returns {type(optimizer).__name__}, not a torch.optim.Optimizer")
    lrs = {group.get("lr") for group in optimizer.param_groups}
    if lrs != {PROBE_LR}:
        raise Failure(f"built with lr={PROBE_LR}, its param groups hold lr {sorted(map(str, lrs))}")
    before = _parameters(module)
    _steps(optimizer, module, 3)
    after = _parameters(module)
    if all(torch.equal(a, b) for a, b in zip(before, after, strict=True)):
        raise Failure("three steps on a non-zero gradient left every parameter unchanged")
    if not all(bool(torch.isfinite(p).all()) for p in after):
        raise Failure("three steps made a parameter non-finite")

    state = optimizer.state_dict()
    twin.load_state_dict(module.state_dict())
    restored = factory(twin.parameters(), lr=PROBE_LR)
    restored.load_state_dict(copy.deepcopy(state))
    found = _difference(state, restored.state_dict(), "state_dict")
    if found:
        raise Failure(f"state_dict() does not round-trip through load_state_dict: {found}")
    _steps(optimizer, module, 2)
    _steps(restored, twin, 2)
    found = _difference(_parameters(module), _parameters(twin), "parameters")
    if found:
        raise Failure(f"a twin loaded from its state_dict steps differently: {found}")

    for group in optimizer.param_groups:
        group["lr"] = 0.0
    frozen = _parameters(module)
    _steps(optimizer, module, 1)
    if _difference(frozen, _parameters(module)):
        raise Failure("a step with lr set to 0 in its param groups moved the parameters (lr must be read at each step)")


# --- algorithms ----------------------------------------------------------------------------
def _small_policy() -> Any:
    from adpo_bench.policy.diffusion import DiffusionConfig, DiffusionPolicy

    task = registry.tasks.get(ALGORITHM_TASK)
    torch.manual_seed(0)
    config = DiffusionConfig(
        obs_dim=task.obs_dim, act_dim=task.act_dim, horizon=task.act_steps, denoising_steps=20, mlp_dims=(32, 32, 32)
    )
    return DiffusionPolicy(config)


def _build_algorithm(cls: Any, policy: Any) -> Any:
    from adpo_bench.algorithms.base import AlgorithmContext, build_config
    from adpo_bench.harness.run_cell import optimizer_factory

    per_role = {role: {"optimizer": "adamw", "hyperparameters": {"weight_decay": 0.0}} for role in cls.roles}
    ctx = AlgorithmContext(
        task=registry.tasks.get(ALGORITHM_TASK),
        policy=policy,
        config=build_config(cls, {}),
        make_optimizer=optimizer_factory(per_role),
        n_envs=ALGORITHM_BUDGET["n_envs"],
        n_steps=ALGORITHM_BUDGET["n_steps"],
        n_iterations=ALGORITHM_BUDGET["n_iterations"],
    )
    torch.manual_seed(0)
    return cls(ctx)


def _pool() -> Any:
    from adpo_bench.harness.rollout import EnvPool
    from adpo_bench.tasks.base import Normalization

    task = registry.tasks.get(ALGORITHM_TASK)
    return EnvPool(task.make_env, ALGORITHM_BUDGET["n_envs"], Normalization.identity(task.obs_dim, task.act_dim))


def _check_actions(result: Any, n: int) -> None:
    task = registry.tasks.get(ALGORITHM_TASK)
    if not (isinstance(result, tuple) and len(result) == 2 and isinstance(result[1], dict)):
        raise Failure("act(obs, deterministic=...) must return (actions, extras dict)")
    actions, extras = result
    expected = (n, task.act_steps, task.act_dim)
    if not isinstance(actions, Tensor) or tuple(actions.shape) != expected:
        shape = tuple(actions.shape) if isinstance(actions, Tensor) else type(actions).__name__
        raise Failure(f"act gives actions of shape {shape}, the task needs {expected}")
    if not bool(torch.isfinite(actions).all()) or actions.abs().max().item() > 1.0 + 1e-6:
        raise Failure("act gives actions outside [-1, 1] or non-finite")
    for key, value in extras.items():
        if not isinstance(value, Tensor) or value.shape[:1] != (n,):
            raise Failure(f"act's extra {key!r} must be a tensor with one row per env")


class _Checked:
    """The algorithm as the rollout sees it, every ``act`` result checked on its way to the envs."""

    def __init__(self, algo: Any) -> None:
        self.algo = algo

    def act(self, obs: Tensor, *, deterministic: bool) -> Any:
        result = self.algo.act(obs, deterministic=deterministic)
        _check_actions(result, obs.shape[0])
        return result

    def observe(self, transition: Any) -> None:
        self.algo.observe(transition)


def _iteration(algo: Any, iteration: int, seed: int, *, evaluate: bool = False) -> dict[str, float]:
    """One iteration as the harness runs it (a rollout, then the update), with an evaluation after it if asked."""
    task = registry.tasks.get(ALGORITHM_TASK)
    pool = _pool()
    try:
        pool.reset(seed)
        pool.collect(_Checked(algo), ALGORITHM_BUDGET["n_steps"])
        metrics = _finite_metrics(algo.update(iteration), f"update({iteration})")
        if evaluate:
            pool.evaluate(_Checked(algo), seed + 1, math.ceil(task.max_episode_steps / task.act_steps) + 1)
    finally:
        pool.close()
    return metrics


def _through_torch_save(state: Any, what: str) -> Any:
    """``state`` after the trip a resume checkpoint makes: torch.save, then torch.load(weights_only=True)."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    buffer.seek(0)
    try:
        return torch.load(buffer, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise Failure(
            f"{what} does not load with torch.load(weights_only=True), as resume checkpoints are read "
            f"(keep to tensors, arrays, numbers, strings, lists and dicts): {type(exc).__name__}: {exc}"
        ) from None


def check_algorithm(name: str, cls: Any) -> None:
    from adpo_bench.algorithms.base import Algorithm
    from adpo_bench.harness.run_cell import global_rng_state, non_finite_tensor, set_global_rng_state

    contracts.check_algorithm(name, cls)
    policy = _small_policy()
    pristine = copy.deepcopy(policy)
    algo = _build_algorithm(cls, policy)
    if not isinstance(algo, Algorithm):
        raise Failure(f"constructing it gives {type(algo).__name__}, not an Algorithm")
    if not algo.networks:
        raise Failure("self.networks is empty, so a checkpoint would hold none of its networks")
    _seed_everything(1)
    _iteration(algo, 0, seed=11, evaluate=True)
    bad = non_finite_tensor(algo)
    if bad:
        raise Failure(f"after update(0) parameter {bad} is non-finite")

    saved = _through_torch_save(algo.state_dict(), "its state_dict()")
    twin = _build_algorithm(cls, pristine)
    twin.load_state_dict(saved)
    found = _difference(algo.state_dict(), twin.state_dict(), "state_dict")
    if found:
        raise Failure(f"state_dict() does not round-trip through load_state_dict: {found}")
    last = ALGORITHM_BUDGET["n_iterations"] - 1
    _seed_everything(2)
    rng = _through_torch_save({"torch": torch.get_rng_state(), **global_rng_state()}, "the RNG state")
    metrics = _iteration(algo, last, seed=22)
    torch.set_rng_state(rng["torch"])  # what a resumed cell gets: the generators its checkpoint saved
    set_global_rng_state(rng)
    twin_metrics = _iteration(twin, last, seed=22)
    found = _difference(metrics, twin_metrics, "metrics") or _difference(
        algo.state_dict(), twin.state_dict(), "state_dict"
    )
    if found:
        raise Failure(f"resumed from its state_dict, it acts or updates differently from the original: {found}")


# --- tasks ---------------------------------------------------------------------------------
def _normalization(task: Any) -> Any:
    """The bounds of the task's default checkpoint where it loads, else [-1, 1] (enough to step the env)."""
    from adpo_bench.checkpoints.io import CheckpointError, load_checkpoint
    from adpo_bench.tasks.base import Normalization

    if task.normalize_from_data and task.default_checkpoint in registry.checkpoints:
        try:
            return load_checkpoint(registry.checkpoints.get(task.default_checkpoint), task)[1]
        except (CheckpointError, RegistryError):
            pass
    return Normalization.identity(task.obs_dim, task.act_dim)


def _chunks(task: Any, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, (TASK_ENVS, task.act_steps, task.act_dim)).astype(np.float32)


def _check_step(task: Any, result: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    n = TASK_ENVS
    if not (isinstance(result, tuple) and len(result) == 5):
        raise Failure("step must return (obs, reward, terminated, truncated, info)")
    obs, reward, terminated, truncated, info = result
    _check_obs(task, obs, "step")
    for label, value in (("reward", reward), ("terminated", terminated), ("truncated", truncated)):
        if np.shape(value) != (n,):
            raise Failure(f"step's {label} has shape {np.shape(value)}, expected ({n},)")
    if not np.isfinite(np.asarray(reward, dtype=np.float64)).all():
        raise Failure("step gives a non-finite reward")
    if not isinstance(info, dict):
        raise Failure("step's info must be a dict")
    for key in ("final_obs", "success", "env_steps"):
        if key not in info:
            raise Failure(f"step's info lacks {key!r} (see adpo_bench/tasks/base.py)")
    if np.shape(info["final_obs"]) != (n, task.obs_dim):
        raise Failure(f"info['final_obs'] has shape {np.shape(info['final_obs'])}, expected ({n}, {task.obs_dim})")
    if np.shape(info["success"]) != (n,) or np.asarray(info["success"]).dtype != np.bool_:
        raise Failure(f"info['success'] must be a ({n},) bool array")
    env_steps = np.asarray(info["env_steps"])
    if env_steps.shape != (n,) or (env_steps < 1).any() or (env_steps > task.act_steps).any():
        raise Failure(f"info['env_steps'] must be ({n},) counts in [1, act_steps={task.act_steps}], got {env_steps}")
    done = np.asarray(terminated, dtype=bool) | np.asarray(truncated, dtype=bool)
    return np.asarray(obs), np.asarray(reward, dtype=np.float64), done, env_steps


def _check_obs(task: Any, obs: Any, where: str) -> None:
    if not isinstance(obs, np.ndarray) or obs.shape != (TASK_ENVS, task.obs_dim) or obs.dtype != np.float32:
        got = f"{obs.shape} {obs.dtype}" if isinstance(obs, np.ndarray) else type(obs).__name__
        raise Failure(f"{where} gives observations {got}, expected a float32 array ({TASK_ENVS}, {task.obs_dim})")
    if not np.isfinite(obs).all():
        raise Failure(f"{where} gives non-finite observations")


def _saves_state(env: Any) -> bool:
    try:
        env.get_state()
    except NotImplementedError:
        return False
    return True


def check_task(name: str, task: Any) -> None:
    from adpo_bench.tasks.base import ChunkedVectorEnv

    reason = task.missing()
    if reason is not None:
        raise Skip(reason)
    normalization = _normalization(task)
    seed = 123
    env = task.make_env(TASK_ENVS, None, normalization)
    twin = None
    try:
        if not isinstance(env, ChunkedVectorEnv):
            raise Failure(f"make_env gives {type(env).__name__}, not a ChunkedVectorEnv (adpo_bench.tasks.base)")
        if env.num_envs != TASK_ENVS:
            raise Failure(f"make_env({TASK_ENVS}, ...) gives {env.num_envs} envs")
        twin = task.make_env(TASK_ENVS, None, normalization)
        obs, _ = env.reset(seed=seed)
        twin_obs, _ = twin.reset(seed=seed)
        _check_obs(task, obs, "reset")
        if not np.array_equal(obs, twin_obs):
            raise Failure("two envs reset with the same seed start from different observations")
        rng = np.random.default_rng(0)
        for step in range(REPRODUCIBLE_STEPS):
            chunk = _chunks(task, rng)
            env.step_async(chunk)
            ours = _check_step(task, env.step_wait())
            theirs = _check_step(task, twin.step(chunk))
            if any(not np.array_equal(a, b) for a, b in zip(ours, theirs, strict=True)):
                raise Failure(f"two envs from the same seed diverge at step {step + 1} under the same actions")
        if _saves_state(env):
            _check_restore(task, env, twin, rng)
        _check_episodes_end(task, env, rng)
    finally:
        env.close()
        if twin is not None:
            twin.close()


def _check_restore(task: Any, env: Any, twin: Any, rng: np.random.Generator) -> None:
    """A twin moved elsewhere, then given ``env``'s saved state, steps exactly as ``env`` does until every
    env has ended an episode (so the state must hold what the next reset draws from, too)."""
    from adpo_bench.harness.run_cell import _to_numpy, _to_torch

    state = _to_numpy(_through_torch_save(_to_torch(env.get_state()), "its env's get_state()"))
    actions, expected = [], []
    ended = np.zeros(TASK_ENVS, dtype=bool)
    for _ in range(math.ceil(task.max_episode_steps / task.act_steps) + 1):
        actions.append(_chunks(task, rng))
        expected.append(_check_step(task, env.step(actions[-1])))
        ended |= expected[-1][2]
        if ended.all():
            break
    twin.reset(seed=TWIN_SEED)  # move the twin elsewhere first, RNG included, so that restoring must do the work
    for _ in range(RESTORE_STEPS):
        twin.step(_chunks(task, rng))
    twin.set_state(state)
    for i, chunk in enumerate(actions):
        got = _check_step(task, twin.step(chunk))
        if any(not np.array_equal(a, b) for a, b in zip(got, expected[i], strict=True)):
            raise Failure(f"an env restored with set_state(get_state()) diverges {i + 1} steps later")


def _check_episodes_end(task: Any, env: Any, rng: np.random.Generator) -> None:
    """From a reset, every env's episode ends within max_episode_steps env steps, as evaluation needs."""
    env.reset(seed=7)
    length = np.zeros(TASK_ENVS, dtype=np.int64)
    ended = np.zeros(TASK_ENVS, dtype=bool)
    for _ in range(math.ceil(task.max_episode_steps / task.act_steps) + 1):
        _, _, done, env_steps = _check_step(task, env.step(_chunks(task, rng)))
        length[~ended] += env_steps[~ended]
        ended |= done
        if ended.all():
            break
    if not ended.all() or length.max() > task.max_episode_steps:
        raise Failure(
            f"an episode did not end within max_episode_steps={task.max_episode_steps} env steps "
            f"(lengths so far {length.tolist()})"
        )


# --- checkpoints ---------------------------------------------------------------------------
def check_checkpoint(name: str, spec: Any) -> None:
    from adpo_bench.checkpoints.io import CheckpointError, load_checkpoint

    contracts.check_checkpoint(name, spec)
    try:
        task = registry.tasks.get(spec.task)
    except RegistryError as exc:
        raise Failure(f"its task {spec.task!r} cannot be used: {exc}") from None
    try:
        policy, normalization = load_checkpoint(spec, task)
    except CheckpointError as exc:
        raise Failure(str(exc)) from None
    for key, value in normalization.to_arrays().items():
        dim = task.obs_dim if key.startswith("obs") else task.act_dim
        if value.shape != (dim,) or not np.isfinite(value).all():
            raise Failure(f"its normalization {key} is not {dim} finite numbers")
    if (normalization.obs_max < normalization.obs_min).any() or (normalization.act_max < normalization.act_min).any():
        raise Failure("its normalization has a max below its min")
    generator = torch.Generator().manual_seed(0)
    batch = 8
    x = torch.randn(batch, task.act_steps, task.act_dim, generator=generator)
    t = torch.randint(0, policy.denoising_steps, (batch,), generator=generator)
    obs = torch.rand(batch, task.obs_dim, generator=generator) * 2 - 1
    with torch.no_grad():
        eps = policy.network(x, t, obs)
    if tuple(eps.shape) != tuple(x.shape) or not bool(torch.isfinite(eps).all()):
        raise Failure(f"its ε-network gives {tuple(eps.shape)} (finite: {bool(torch.isfinite(eps).all())})")


# --- executors -----------------------------------------------------------------------------
TINY_CELL_SUITE = """
[suite]
name = "conformance"
tasks = ["reach"]
algorithms = ["dppo"]
optimizers = ["adamw"]
seeds = [0]

[budget]
n_iterations = 2
n_envs = 4
n_steps = 5
eval_every = 1
n_eval_envs = 4

[optimizers.adamw]
weight_decay = 0.0

[algorithms.dppo]
batch_size = 20
update_epochs = 1
"""


def _accepts(factory: Callable[..., Any], key: str) -> bool:
    try:
        return key in inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return False


def check_executor(name: str, factory: Callable[..., Any], options: dict[str, Any] | None = None) -> None:
    from adpo_bench.executors.base import ExecutorUnavailable, Job, Outcome
    from adpo_bench.extras import MissingExtra
    from adpo_bench.harness.plan import plan
    from adpo_bench.harness.run_cell import prepare_cell
    from adpo_bench.harness.suite import parse_suite
    from adpo_bench.store.layout import DONE, ResultStore

    with tempfile.TemporaryDirectory(prefix="adpo-bench-check-") as folder:
        root = Path(folder)
        given = dict(options or {})
        if _accepts(factory, "folder") and "folder" not in given:
            given["folder"] = str(root / "executor")  # its own logs stay inside the temporary folder
        try:
            executor = factory(workers=1, threads=1, **given)
        except (ExecutorUnavailable, MissingExtra) as exc:
            raise Skip(str(exc)) from None
        try:
            suite = parse_suite(tomllib.loads(TINY_CELL_SUITE), "<conformance>")
            (cell,) = plan(suite)
            cell_dir = ResultStore(root / "results").cell_dir(suite.name, cell.relpath)
            prepare_cell(cell_dir, cell)
            job = Job(cell.label, cell_dir.path)
            reported: list[tuple[Job, Outcome]] = []
            executor.run([job], lambda j, o: reported.append((j, o)))
        finally:
            close = getattr(executor, "close", None)
            if callable(close):
                close()
        if [j for j, _ in reported] != [job]:
            raise Failure(f"on_done was called {len(reported)} times for one job")
        outcome = reported[0][1]
        if not outcome.ok:
            raise Failure(f"the tiny cell did not succeed: {outcome.error}")
        if cell_dir.status() != DONE:
            raise Failure(f"on_done reported success but the cell's status is {cell_dir.status()!r}")
        if len(cell_dir.curve()) != 3:
            raise Failure(f"the tiny cell's curve has {len(cell_dir.curve())} evaluations, expected 3")


# --- driving -------------------------------------------------------------------------------
CHECKS: dict[str, Callable[[str, Any], None]] = {
    "optimizers": check_optimizer,
    "checkpoints": check_checkpoint,
    "algorithms": check_algorithm,
    "tasks": check_task,
}


def check(kind: str, name: str, *, executor_options: dict[str, Any] | None = None) -> Result:
    """Run the contract test of registry ``kind``'s item ``name``; never raises for the item's faults."""
    reg = registry.ALL[kind]
    distribution = reg.distribution(name)
    start = time.perf_counter()

    def result(status: str, reason: str = "") -> Result:
        return Result(kind, name, status, reason, time.perf_counter() - start, distribution)

    try:
        obj = reg.get(name)
        if kind == "executors":
            check_executor(name, obj, executor_options)
        else:
            CHECKS[kind](name, obj)
    except Skip as exc:
        return result(SKIPPED, str(exc))
    except (Failure, RegistryError, contracts.ContractError) as exc:
        return result(FAILED, exc.args[0] if exc.args else type(exc).__name__)
    except Exception as exc:  # the item raised where its contract says it works
        return result(FAILED, f"{type(exc).__name__}: {exc}")
    return result(OK)


def items(names: Iterable[str] = (), kinds: Iterable[str] = KINDS) -> list[tuple[str, str]]:
    """(kind, name) for each requested name (``kind:name`` or a bare name, looked up in every registry),
    or every registered item of ``kinds`` when no name is given; :class:`RegistryError` for an unknown one."""
    kinds = [k for k in KINDS if k in set(kinds)]
    names = list(names)
    if not names:
        return [(kind, name) for kind in kinds for name in registry.ALL[kind].names()]
    out: list[tuple[str, str]] = []
    for text in names:
        prefix, sep, bare = text.partition(":")
        kind = next((k for k in KINDS if sep and prefix in (k, LABELS[k])), None)
        if kind is not None:
            if bare not in registry.ALL[kind]:
                registry.ALL[kind].get(bare)  # raises the registry's "unknown …; did you mean" error
            out.append((kind, bare))
            continue
        found = [(k, text) for k in kinds if text in registry.ALL[k]]
        if not found:
            known = sorted({n for k in kinds for n in registry.ALL[k].names()})
            close = difflib.get_close_matches(text, known, n=3, cutoff=0.5)
            hint = f"; did you mean {' or '.join(map(repr, close))}?" if close else ""
            raise RegistryError(f"nothing registered is named {text!r}{hint}")
        out += [item for item in found if item not in out]
    return out
