"""Run one cell: load its checkpoint, fine-tune, evaluate, record, checkpoint, resume.

Training episodes continue across iterations, as in the reference's gym configs (the budget's
``reset_every_iteration`` resets them instead). Checkpoints hold the envs' own state where the
task can save it, so a cell resumed after a kill continues exactly as if it had never stopped;
for a task that cannot, the envs restart from a seed derived from (cell seed, iteration) and the
cell's summary lists that resume as inexact. Evaluation runs one full episode on each eval env
from the same start states every time, inside a forked RNG, so it never perturbs training.

Divergence is an outcome, not a failure: when an iteration's losses or metrics, a network's
parameters or an evaluation turn non-finite, the cell stops there, before anything non-finite is
checkpointed or logged, and records where (``diverged.json``) with the evaluations it made; the
leaderboard scores the evaluations it never made at the task's floor (report/collect.py).
"""

from __future__ import annotations

import math
import platform
import random
import sys
import time
import traceback
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from adpo_bench import registry
from adpo_bench.algorithms.base import Algorithm, AlgorithmContext, OptimizerFactory, build_config
from adpo_bench.checkpoints.io import CheckpointError, load_checkpoint
from adpo_bench.cpus import rollout_threads, threads_per_cell
from adpo_bench.fileio import CorruptFile, remove_stale_temporaries, sync_jsonl
from adpo_bench.harness.plan import Cell
from adpo_bench.harness.rollout import EnvPool, EpisodeStats
from adpo_bench.harness.suite import budget_value
from adpo_bench.loggers import LoggerRun, Loggers, chosen_loggers
from adpo_bench.specs import TaskSpec
from adpo_bench.store.layout import CellDir
from adpo_bench.store.provenance import provenance

EVAL_SEED_OFFSET = 1_000_003


def optimizer_factory(per_role: dict[str, dict[str, Any]]) -> OptimizerFactory:
    """The harness's injection point: role → the optimizer the cell's config names for it."""

    def make(role: str, params: Iterable[Any], lr: float, **defaults: Any) -> torch.optim.Optimizer:
        entry = per_role[role]
        factory = registry.optimizers.get(entry["optimizer"])
        return factory(params, lr=lr, **{**defaults, **entry["hyperparameters"]})  # type: ignore[no-any-return]

    return make


def seed_global_rngs(seed: int) -> None:
    """Seed torch's, numpy's and Python's global generators, so that a plugin drawing from any of them is
    reproducible; all three are checkpointed (:func:`global_rng_state`)."""
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


def global_rng_state() -> dict[str, Any]:
    """numpy's and Python's global generator states as tensors and numbers (a weights-only checkpoint holds them)."""
    _, keys, position, has_gauss, gauss = np.random.get_state(legacy=True)  # type: ignore[misc]
    version, internal, python_gauss = random.getstate()
    return {
        "numpy": {
            "keys": torch.from_numpy(np.asarray(keys).astype(np.int64)),
            "pos": int(position),
            "has_gauss": int(has_gauss),
            "gauss": float(gauss),
        },
        "python": {
            "version": int(version),
            "internal": torch.tensor(internal, dtype=torch.int64),
            "gauss": python_gauss,
        },
    }


def set_global_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`global_rng_state` saved (a checkpoint from before it saved them restores nothing)."""
    if "numpy" in state:
        saved = state["numpy"]
        keys = saved["keys"].numpy().astype(np.uint32)
        np.random.set_state(("MT19937", keys, saved["pos"], saved["has_gauss"], saved["gauss"]))
    if "python" in state:
        saved = state["python"]
        random.setstate((saved["version"], tuple(int(v) for v in saved["internal"].tolist()), saved["gauss"]))


def check_identity(cell: Cell, recorded_id: Any, cell_dir: CellDir) -> None:
    """A cell's stored config must hash to its id: an edited config under an old id would pass for its result."""
    if recorded_id != cell.cell_id:
        raise CorruptFile(
            f"{cell_dir.cell_json}: its config hashes to cell id {cell.cell_id}, not the {recorded_id} it is stored "
            "under (was it edited?); restore it, or delete the folder to run the cell afresh"
        )


def iteration_seed(seed: int, iteration: int) -> int:
    return int(np.random.SeedSequence([seed, iteration]).generate_state(1)[0])


def _episode_row(task: TaskSpec, stats: EpisodeStats) -> dict[str, Any]:
    returns = np.asarray(stats.returns)
    mean = float(returns.mean())
    normalized = task.normalized_score(mean)
    return {
        "eval_return_mean": mean,
        "eval_return_std": float(returns.std()),
        "normalized_score": normalized,
        "success_rate": float(np.mean(stats.successes)) if task.has_success else None,
        "n_episodes": len(returns),
        "episode_length_mean": float(np.mean(stats.lengths)),
    }


def non_finite_value(row: dict[str, Any]) -> str | None:
    """The first key of ``row`` whose number is NaN or infinite."""
    for key, value in row.items():
        if isinstance(value, float) and not math.isfinite(value):
            return key
    return None


def non_finite_tensor(algorithm: Algorithm) -> str | None:
    """``network.parameter`` of the first floating-point parameter or buffer holding a NaN or inf."""
    for network, module in algorithm.networks.items():
        for name, tensor in module.state_dict().items():
            if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
                return f"{network}.{name}"
    return None


def evaluation_schedule(n_iterations: int, eval_every: int) -> list[int]:
    return [i for i in range(1, n_iterations + 1) if i % eval_every == 0 or i == n_iterations]


@dataclass
class Progress:
    iteration: int = 0
    env_steps: int = 0
    elapsed: float = 0.0
    resumes: list[dict[str, Any]] = field(default_factory=list)


def _to_torch(obj: Any) -> Any:
    """numpy arrays → tensors, recursively, so env states load with ``weights_only=True``."""
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(obj.copy())
    if isinstance(obj, dict):
        return {k: _to_torch(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_to_torch(v) for v in obj]
    return obj


def _to_numpy(obj: Any) -> Any:
    if isinstance(obj, torch.Tensor):
        return obj.numpy()
    if isinstance(obj, dict):
        return {k: _to_numpy(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_to_numpy(v) for v in obj]
    return obj


class CellRunner:
    def __init__(self, cell: Cell, cell_dir: CellDir, *, threads: int | None = None) -> None:
        self.cell, self.dir = cell, cell_dir
        config = cell.config
        self.budget = config["budget"]
        self.threads = threads or threads_per_cell(1)
        self.device = torch.device(cell.execution.get("device", "cpu"))
        self.task: TaskSpec = registry.tasks.get(cell.task)
        checkpoint = registry.checkpoints.get(config["checkpoint"]["name"])
        if checkpoint.sha256 != config["checkpoint"]["sha256"]:
            raise CheckpointError(
                f"checkpoint {checkpoint.name!r} changed since this cell was planned "
                f"({config['checkpoint']['sha256'][:12]}… → {checkpoint.sha256[:12]}…); plan the suite again"
            )
        policy, self.normalization = load_checkpoint(checkpoint, self.task)
        algo_cls = registry.algorithms.get(cell.algorithm)
        seed_global_rngs(cell.seed)
        self.algo: Algorithm = algo_cls(
            AlgorithmContext(
                task=self.task,
                policy=policy.to(self.device),
                config=build_config(algo_cls, config["algorithm"]["params"]),
                make_optimizer=optimizer_factory(config["optimizers"]),
                n_envs=self.budget["n_envs"],
                n_steps=self.budget["n_steps"],
                n_iterations=self.budget["n_iterations"],
                device=self.device,
            )
        )
        workers = bool(cell.execution.get("env_workers", 0))
        groups = self.budget["env_groups"]
        self.train_envs = EnvPool(
            self.task.make_env,
            self.budget["n_envs"],
            self.normalization,
            n_groups=groups,
            workers=workers,
            device=self.device,
            time_limits_terminal=self.task.reference_time_limit_terminal
            and budget_value(self.budget, "reference_time_limits"),
            act_on_final_obs=self.algo.acts_on_final_obs,
        )
        n_eval = self.budget["n_eval_envs"]
        self.eval_envs = EnvPool(
            self.task.make_env,
            n_eval,
            self.normalization,
            n_groups=groups if n_eval % groups == 0 else 1,
            workers=workers,
            device=self.device,
        )
        self.eval_steps = math.ceil(self.task.max_episode_steps / self.task.act_steps) + 1
        self.checkpoint_every = cell.execution.get("checkpoint_every") or self.budget["eval_every"]
        self.loggers = Loggers([], LoggerRun(cell.label, cell.cell_id, {}, cell_dir.path, 0))

    def close(self) -> None:
        self.loggers.close()
        self.train_envs.close()
        self.eval_envs.close()

    def _open_loggers(self, start_step: int) -> None:
        cell = self.cell
        run = LoggerRun(
            f"{cell.suite}/{cell.task}/{cell.algorithm}/{cell.arm}/seed{cell.seed}",
            cell.cell_id,
            cell.config,
            self.dir.path,
            start_step,
        )
        self.loggers = Loggers(chosen_loggers(cell.execution), run)

    def evaluate(self, progress: Progress) -> dict[str, Any]:
        """One full episode on each eval env with the policy as it is, seeded by the cell and ``progress``."""
        torch.set_num_threads(self.rollout_threads)
        with torch.random.fork_rng(devices=[self.device] if self.device.type == "cuda" else []):
            torch.manual_seed(self.cell.seed + EVAL_SEED_OFFSET + progress.iteration)
            stats = self.eval_envs.evaluate(self.algo, self.cell.seed + EVAL_SEED_OFFSET, self.eval_steps)
        return {"iteration": progress.iteration, "env_steps": progress.env_steps, **_episode_row(self.task, stats)}

    def _rng_state(self) -> dict[str, Any]:
        state = {"torch": torch.get_rng_state(), **global_rng_state()}
        if self.device.type == "cuda":
            state["cuda"] = torch.cuda.get_rng_state(self.device)
        return state

    @property
    def rollout_threads(self) -> int:
        return rollout_threads(self.threads, int(self.cell.execution.get("env_workers", 0)))

    def _pin_threads(self, state: dict[str, Any] | None) -> None:
        """Run with the thread count the cell started with: it changes how matmuls split their sums,
        so a resume with another count would not continue the curve to the bit."""
        pinned = state.get("threads") if state is not None else None
        if pinned and pinned != self.threads:
            print(
                f"adpo-bench: {self.cell.label}: resuming with the {pinned} torch thread(s) it started with, "
                f"not {self.threads}, so that it continues exactly",
                file=sys.stderr,
                flush=True,
            )
            self.threads = int(pinned)

    def _save(self, progress: Progress, curve: list[dict[str, Any]], iterations: list[dict[str, Any]]) -> None:
        state = {
            "iteration": progress.iteration,
            "env_steps": progress.env_steps,
            "elapsed": progress.elapsed,
            "resumes": progress.resumes,
            "algorithm": self.algo.state_dict(),
            "rng": self._rng_state(),
            "threads": self.threads,
            "envs": _to_torch(self.train_envs.state()),
        }
        self.dir.save_checkpoint(state, curve, iterations)

    def run(self, *, progress_bar: bool = False) -> dict[str, Any]:
        n_iterations = self.budget["n_iterations"]
        steps_per_iteration = self.budget["n_envs"] * self.budget["n_steps"] * self.task.act_steps
        notes: list[str] = []

        def say(message: str) -> None:
            notes.append(message)
            print(f"adpo-bench: {message}", file=sys.stderr, flush=True)

        state = self.dir.load_checkpoint(say)
        self._pin_threads(state)
        if state is not None:
            self.algo.load_state_dict(state["algorithm"])
            torch.set_rng_state(state["rng"]["torch"])
            set_global_rng_state(state["rng"])
            if "cuda" in state["rng"]:
                torch.cuda.set_rng_state(state["rng"]["cuda"], self.device)
            progress = Progress(state["iteration"], state["env_steps"], state["elapsed"], list(state["resumes"]))
            curve, iterations = list(state["curve"]), list(state["iterations"])
            exact = state["envs"] is not None
            if exact:
                self.train_envs.load_state(_to_numpy(state["envs"]))
            else:
                self.train_envs.reset(iteration_seed(self.cell.seed, progress.iteration))
            progress.resumes.append({"iteration": progress.iteration, "exact": exact, **_recovered(notes)})
        else:
            self.dir.reset_logs()
            progress = Progress()
            if notes:
                progress.resumes.append({"iteration": 0, "exact": True, **_recovered(notes)})
            self.train_envs.reset(iteration_seed(self.cell.seed, 0))
            start = time.perf_counter()
            curve, iterations = [self.evaluate(progress)], []
            progress.elapsed += time.perf_counter() - start
            curve[-1].update(wall_time=progress.elapsed, env_steps_per_s=None)
            self._save(progress, curve, iterations)

        self._open_loggers(0 if state is None else progress.iteration + 1)
        if state is None:
            self.loggers.log("eval", curve[0])
        bar = tqdm(
            total=n_iterations,
            initial=progress.iteration,
            desc=self.cell.label,
            leave=False,
            disable=not progress_bar,
            unit="it",
        )
        while progress.iteration < n_iterations:
            it = progress.iteration
            t0 = time.perf_counter()
            if it > 0 and self.budget["reset_every_iteration"]:
                self.train_envs.reset(iteration_seed(self.cell.seed, it))
            torch.set_num_threads(self.rollout_threads)
            episodes = self.train_envs.collect(self.algo, self.budget["n_steps"])
            t1 = time.perf_counter()
            torch.set_num_threads(self.threads)
            metrics = self.algo.update(it)
            t2 = time.perf_counter()
            row = {
                "iteration": it + 1,
                "env_steps": progress.env_steps + steps_per_iteration,
                "rollout_s": t1 - t0,
                "update_s": t2 - t1,
                "env_steps_per_s": steps_per_iteration / (t2 - t0),
                "rollout_env_steps_per_s": steps_per_iteration / (t1 - t0),
                "train_return_mean": float(np.mean(episodes.returns)) if episodes.returns else None,
                "train_episodes": len(episodes.returns),
                **{k: float(v) for k, v in metrics.items()},
            }
            bad = non_finite_value(row)
            tensor = None if bad is not None else non_finite_tensor(self.algo)
            if bad is not None or tensor is not None:
                quantity = bad if bad is not None else f"parameter {tensor}"
                value = repr(row[bad]) if bad is not None else "non-finite"
                bar.close()
                return self._diverged(it + 1, quantity, value, progress, curve, iterations)
            progress.iteration += 1
            progress.env_steps += steps_per_iteration
            progress.elapsed += t2 - t0
            iterations.append(row)
            self.dir.append_iteration(row)  # a live view; a resume rewrites the rows past its checkpoint
            self.loggers.log("train", row)
            if progress.iteration % self.budget["eval_every"] == 0 or progress.iteration == n_iterations:
                t3 = time.perf_counter()
                evaluation = self.evaluate(progress)
                progress.elapsed += time.perf_counter() - t3
                bad = non_finite_value(evaluation)
                if bad is not None:
                    bar.close()
                    return self._diverged(
                        progress.iteration, f"evaluation {bad}", repr(evaluation[bad]), progress, curve, iterations
                    )
                since = [r for r in iterations if r["iteration"] > curve[-1]["iteration"]]
                seconds = sum(r["rollout_s"] + r["update_s"] for r in since)
                evaluation.update(
                    wall_time=progress.elapsed, env_steps_per_s=len(since) * steps_per_iteration / seconds
                )
                curve.append(evaluation)
                self.loggers.log("eval", evaluation)
            if progress.iteration % self.checkpoint_every == 0 or progress.iteration == n_iterations:
                self._save(progress, curve, iterations)
            bar.update(1)
            bar.set_postfix(ret=f"{curve[-1]['eval_return_mean']:.1f}")
        bar.close()
        summary = {
            **summarize(self.task, curve, iterations, progress),
            "outcome": "finished",
            "torch_threads": self.threads,
        }
        self.dir.mark_done(summary)
        return summary

    def _diverged(
        self,
        iteration: int,
        quantity: str,
        value: str,
        progress: Progress,
        curve: list[dict[str, Any]],
        iterations: list[dict[str, Any]],
    ) -> dict[str, Any]:
        """Record the finite part of the run and where it stopped; nothing non-finite is written."""
        steps_per_iteration = self.budget["n_envs"] * self.budget["n_steps"] * self.task.act_steps
        planned = evaluation_schedule(self.budget["n_iterations"], self.budget["eval_every"])
        divergence = {
            "iteration": iteration,
            "quantity": quantity,
            "value": value,
            "last_evaluation": curve[-1]["iteration"],
            "unevaluated": [[i, i * steps_per_iteration] for i in planned if i > curve[-1]["iteration"]],
        }
        sync_jsonl(self.dir.curve_jsonl, curve)
        sync_jsonl(self.dir.iterations_jsonl, iterations)
        summary = {**summarize(self.task, curve, iterations, progress), "outcome": "diverged", "diverged": divergence}
        summary["torch_threads"] = self.threads
        self.dir.mark_diverged(divergence, summary)
        print(
            f"adpo-bench: {self.cell.label} diverged at iteration {iteration} ({quantity} is {value}); "
            "recorded as a diverged outcome",
            file=sys.stderr,
            flush=True,
        )
        return summary


def _recovered(notes: list[str]) -> dict[str, Any]:
    return {"recovered": notes} if notes else {}


def summarize(
    task: TaskSpec, curve: list[dict[str, Any]], iterations: list[dict[str, Any]], progress: Progress
) -> dict[str, Any]:
    last = curve[-1]
    return {
        "pretrained_return": curve[0]["eval_return_mean"],
        "pretrained_normalized_score": curve[0]["normalized_score"],
        "pretrained_success_rate": curve[0]["success_rate"],
        "final_return": last["eval_return_mean"],
        "final_normalized_score": last["normalized_score"],
        "final_success_rate": last["success_rate"],
        "best_return": max(r["eval_return_mean"] for r in curve),
        "iterations": progress.iteration,
        "env_steps": progress.env_steps,
        "wall_time_s": progress.elapsed,
        "mean_env_steps_per_s": float(np.mean([r["env_steps_per_s"] for r in iterations])) if iterations else None,
        "n_evaluations": len(curve),
        "resumes": progress.resumes,
    }


def run_cell(cell_dir: CellDir, *, threads: int | None = None, progress_bar: bool = False) -> dict[str, Any]:
    """Run (or resume) the cell stored in ``cell_dir``; records a failure before re-raising it."""
    try:
        record = cell_dir.read_cell()["cell"]
        cell = Cell.from_record(record)
        check_identity(cell, record["cell_id"], cell_dir)
    except (KeyError, TypeError) as exc:
        raise CorruptFile(
            f"{cell_dir.cell_json} is corrupt (lacks {exc}); restore it, or delete the folder {cell_dir.path} "
            "to run the cell afresh"
        ) from None
    with cell_dir.lock():
        if cell_dir.summary_json.exists():
            return cell_dir.summary() or {}
        remove_stale_temporaries(cell_dir.path)
        runner = None
        try:
            runner = CellRunner(cell, cell_dir, threads=threads)
            summary = runner.run(progress_bar=progress_bar)
        except BaseException as exc:
            if not isinstance(exc, KeyboardInterrupt | SystemExit):  # interrupted or told to exit (requeue): no failure
                cell_dir.mark_failed(
                    {
                        "error": f"{type(exc).__name__}: {exc}",
                        "traceback": traceback.format_exc(),
                        "host": platform.node(),
                        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
                    }
                )
            raise
        finally:
            if runner is not None:
                runner.close()
        cell_dir.failed_json.unlink(missing_ok=True)
        return summary


def prepare_cell(cell_dir: CellDir, cell: Cell) -> None:
    """Write ``cell.json`` (config + provenance) unless it already holds this cell."""
    if cell_dir.cell_json.exists():
        existing = cell_dir.read_cell().get("cell", {})
        if existing.get("cell_id") == cell.cell_id:
            try:
                stored = Cell.from_record(existing)
            except (KeyError, TypeError):
                raise CorruptFile(f"{cell_dir.cell_json} is corrupt; restore it, or delete the folder") from None
            check_identity(stored, cell.cell_id, cell_dir)
            return
    cell_dir.write_cell({"cell": cell.record(), "provenance": provenance(cell)})
