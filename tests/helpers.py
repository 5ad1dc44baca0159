"""Small suites and stores for tests."""

from __future__ import annotations

import contextlib
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from adpo_bench import registry
from adpo_bench.checkpoints.io import load_checkpoint
from adpo_bench.fileio import file_sha256
from adpo_bench.harness.plan import Cell, plan, select
from adpo_bench.harness.run_cell import prepare_cell
from adpo_bench.harness.suite import load_suite
from adpo_bench.store.layout import CellDir, ResultStore

TINY_SUITE = """
[suite]
name = "tiny"
tasks = ["reach"]
algorithms = ["dppo"]
optimizers = ["adamw", "adapg"]
seeds = [0, 1]

[budget]
n_iterations = {n_iterations}
n_envs = 8
n_steps = 10
eval_every = 2
n_eval_envs = 8

[optimizers.adapg]
lam = 0.9

[algorithms.dppo]
batch_size = 40
update_epochs = 2
"""

# fields of a cell's curve and iteration rows that legitimately differ between identical runs
TIMING = {"wall_time", "env_steps_per_s", "rollout_s", "update_s", "rollout_env_steps_per_s"}


def algorithm_suite(algorithm: str, params: str) -> str:
    """A one-seed suite of ``algorithm`` (its parameters the TOML lines ``params``) on reach, both arms;
    ``n_iterations`` stays a format field for :func:`write_suite`."""
    return f"""
[suite]
name = "tiny-{algorithm}"
tasks = ["reach"]
algorithms = ["{algorithm}"]
optimizers = ["adamw", "adapg"]
seeds = [0]

[budget]
n_iterations = {{n_iterations}}
n_envs = 8
n_steps = 10
eval_every = 2
n_eval_envs = 8

[optimizers.adamw]
weight_decay = 0.0

[optimizers.adapg]
lam = 0.9

[algorithms.{algorithm}]
{params}
"""


def without_timing(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows without wall-clock fields, which legitimately differ between runs."""
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


@contextlib.contextmanager
def failing_update(cls: type, iteration: int, message: str = "stop here") -> Iterator[None]:
    """Inside the block, ``cls.update`` raises FloatingPointError(``message``) at ``iteration``."""
    original = cls.update

    def failing(self: Any, it: int) -> dict[str, float]:
        if it == iteration:
            raise FloatingPointError(message)
        return original(self, it)  # type: ignore[no-any-return]

    cls.update = failing
    try:
        yield
    finally:
        cls.update = original


def write_suite(folder: Path, n_iterations: int = 4, text: str = TINY_SUITE) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "tiny.toml"
    path.write_text(text.format(n_iterations=n_iterations))
    return path


def tiny_cell(
    folder: Path, n_iterations: int = 4, arm: str = "adapg", seed: int = 0, text: str = TINY_SUITE
) -> tuple[Cell, CellDir]:
    suite = load_suite(str(write_suite(folder, n_iterations, text)))
    (cell,) = select(plan(suite), arms=[arm], seeds=[seed])
    cell_dir = ResultStore(folder / "results").cell_dir(suite.name, cell.relpath)
    prepare_cell(cell_dir, cell)
    return cell, cell_dir


def make_distribution(root: Path, name: str, entry_points: dict[str, dict[str, str]], module_source: str = "") -> None:
    """Write ``name-0.1.dist-info`` (and an optional module ``name_plugin``) under ``root``."""
    dist_info = root / f"{name}-0.1.dist-info"
    dist_info.mkdir(parents=True)
    (dist_info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    lines = []
    for group, entries in entry_points.items():
        lines.append(f"[{group}]")
        lines += [f"{k} = {v}" for k, v in entries.items()]
    (dist_info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    if module_source:
        (root / f"{name.replace('-', '_')}_plugin.py").write_text(module_source)


def kill_mid_run(cell_dir: CellDir, after_iterations: int = 3, timeout: float = 300.0) -> None:
    """Run the cell as ``adpo-bench cell run`` would and SIGKILL it once ``after_iterations`` iteration
    rows are on disk."""
    command = [sys.executable, "-m", "adpo_bench", "cell", "run", str(cell_dir.path), "--threads", "1"]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ.copy())
    deadline = time.time() + timeout
    while time.time() < deadline and len(cell_dir.iterations()) < after_iterations and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, "the cell finished (or failed) before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()


def assert_shipped_checkpoint_acts(task_name: str, chunks: int) -> None:
    """The task's default checkpoint matches its pinned hash and, in 2 envs for ``chunks`` chunks, acts within
    [-1, 1] with the task's dims and gets finite observations and rewards."""
    task = registry.tasks.get(task_name)
    spec = registry.checkpoints.get(task.default_checkpoint)
    assert spec.task == task_name and spec.path.exists()
    assert file_sha256(spec.path) == spec.sha256
    policy, norm = load_checkpoint(spec, task)
    env = task.make_env(2, 0, norm)
    obs, _ = env.reset(seed=0)
    torch.manual_seed(0)
    with torch.no_grad():
        for _ in range(chunks):
            actions, _ = policy.sample(torch.from_numpy(obs), deterministic=True)
            assert actions.shape == (2, task.act_steps, task.act_dim)
            assert torch.all(actions.abs() <= 1.0)
            obs, reward, _, _, _ = env.step(actions.numpy())
            assert obs.shape == (2, task.obs_dim) and np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    env.close()


def evaluate_as_the_cli_does(checkpoint: str, episodes: int) -> dict[str, Any]:
    """``adpo-bench evaluate CHECKPOINT --episodes N`` in process, with the CLI's one torch thread."""
    from adpo_bench.harness.evaluate import evaluate_checkpoint

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return evaluate_checkpoint(checkpoint, episodes=episodes)
    finally:
        torch.set_num_threads(threads)


README = Path(__file__).resolve().parents[1] / "README.md"


def readme_pretrained_success(task: str, table: str) -> float:
    """The pre-trained success rate in a README checkpoint table (the row's last cell, ``**N %**``), as a fraction."""
    row = re.search(rf"^\| {task} \|.*\| \*\*(\d+) %\*\* \|$", README.read_text(), re.MULTILINE)
    assert row, f"README.md: no pre-trained success for {task} in its {table} checkpoint table"
    return int(row[1]) / 100


def assert_success_rate_matches(measured: float, readme: float, episodes: int) -> None:
    """``measured`` over ``episodes`` is the README's rate as a rerun on another CPU kind can reproduce it: there the
    episodes drift apart in floating point, so the two rates are two samples and may differ by 3 standard errors
    of their difference (and by one episode on any machine)."""
    tolerance = max(1 / episodes + 1e-3, 3 * math.sqrt(2 * readme * (1 - readme) / episodes))
    assert abs(measured - readme) <= tolerance, (measured, readme, tolerance)
