"""A MuJoCo cell killed with SIGKILL mid-run resumes to exactly the curve of an uninterrupted run: the
checkpoint carries the simulator state of every training env, so the episodes continue where they were."""

from __future__ import annotations

from pathlib import Path

import pytest

from adpo_bench.harness.run_cell import run_cell
from adpo_bench.store.layout import DONE, PARTIAL

from .helpers import kill_mid_run, tiny_cell, without_timing

# DPPO on Hopper, small: 4 envs x 25 chunk steps (100 env steps; episodes run across iterations), 2
# minibatches x 2 epochs, an evaluation (and checkpoint) every 2 of 8 iterations on 2 eval envs
HOPPER_SUITE = """
[suite]
name = "tiny-hopper"
tasks = ["hopper"]
algorithms = ["dppo"]
optimizers = ["adamw", "adapg"]
seeds = [0]

[budget]
n_iterations = {n_iterations}
n_envs = 4
n_steps = 25
eval_every = 2
n_eval_envs = 2

[optimizers.adamw]
weight_decay = 0.0

[optimizers.adapg]
lam = 0.9
omega = 1.2

[algorithms.dppo]
batch_size = 50
update_epochs = 2
critic_dims = [64, 64, 64]
"""


@pytest.mark.slow
def test_a_killed_hopper_cell_resumes_to_the_uninterrupted_curve(tmp_path: Path):
    _, reference = tiny_cell(tmp_path / "ref", n_iterations=8, text=HOPPER_SUITE)
    run_cell(reference)
    assert reference.status() == DONE

    _, cell_dir = tiny_cell(tmp_path / "killed", n_iterations=8, text=HOPPER_SUITE)
    kill_mid_run(cell_dir, timeout=300)
    assert cell_dir.status() == PARTIAL
    recorded = cell_dir.curve()
    assert 1 < len(recorded) < 5  # killed after a checkpoint, before the last one

    summary = run_cell(cell_dir)
    assert cell_dir.status() == DONE
    assert [r["exact"] for r in summary["resumes"]] == [True]  # the simulator state was restored
    assert without_timing(cell_dir.curve()) == without_timing(reference.curve())
    assert without_timing(cell_dir.iterations()) == without_timing(reference.iterations())
    assert cell_dir.curve()[: len(recorded)] == recorded
    # the training episodes ran across iterations, so the restored state was mid-episode
    assert any(r["train_episodes"] == 0 for r in reference.iterations())
