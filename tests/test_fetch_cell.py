"""A Fetch (push) cell end to end in seconds: it runs from the shipped checkpoint, records success
rates, and resumes exactly after an interruption (Fetch's goal and the stale kinematics MuJoCo leaves
after a step are part of the saved env state)."""

from __future__ import annotations

from pathlib import Path

import pytest

from adpo_bench.algorithms.dppo import DPPO
from adpo_bench.harness.run_cell import run_cell

from .helpers import failing_update, tiny_cell, without_timing

pytest.importorskip("gymnasium_robotics")

# 2 envs x 8 chunks per iteration (a 13-chunk episode spans iterations), 4 evaluation episodes every 2.
FETCH_SUITE = """
[suite]
name = "tiny-fetch"
tasks = ["fetch-push"]
algorithms = ["dppo"]
optimizers = ["adamw", "adapg"]
seeds = [0]

[budget]
n_iterations = {n_iterations}
n_envs = 2
n_steps = 8
eval_every = 2
n_eval_envs = 4

[optimizers.adamw]
weight_decay = 0.0

[algorithms.dppo]
batch_size = 8
update_epochs = 2
critic_dims = [32, 32, 32]
"""


def test_a_fetch_cell_runs_and_resumes_to_the_uninterrupted_curve(tmp_path: Path):
    _, reference = tiny_cell(tmp_path / "ref", n_iterations=4, text=FETCH_SUITE)
    summary = run_cell(reference)
    curve = reference.curve()
    assert [r["iteration"] for r in curve] == [0, 2, 4]
    assert all(r["n_episodes"] == 4 and r["success_rate"] in (0.0, 0.25, 0.5, 0.75, 1.0) for r in curve)
    assert summary["final_success_rate"] == curve[-1]["success_rate"]
    assert sum(r["train_episodes"] for r in reference.iterations()) == 4  # 32 chunks per env: two episodes each

    _, cell_dir = tiny_cell(tmp_path / "stopped", n_iterations=4, text=FETCH_SUITE)
    with failing_update(DPPO, 3), pytest.raises(FloatingPointError):
        run_cell(cell_dir)
    summary = run_cell(cell_dir)
    assert [r["exact"] for r in summary["resumes"]] == [True]
    assert without_timing(cell_dir.curve()) == without_timing(curve)
    assert without_timing(cell_dir.iterations()) == without_timing(reference.iterations())
