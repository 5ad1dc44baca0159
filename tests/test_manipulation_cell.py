"""A robomimic (lift) cell end to end: it runs, records success rates, and resumes exactly.

The checkpoint carries every training env's robosuite state (MuJoCo's integration state, the env's
RNG, the gripper's command integrator and the controller's episode references), so a cell stopped
mid-episode continues as if it had never stopped.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from adpo_bench.algorithms.dppo import DPPO
from adpo_bench.harness.run_cell import run_cell
from adpo_bench.store.layout import DONE, PARTIAL

from .helpers import failing_update, kill_mid_run, tiny_cell, without_timing

pytest.importorskip("robosuite")

# DPPO on lift, small: 2 envs x 10 chunks (80 env steps per iteration; a 300-step episode spans
# several iterations), one evaluation episode every 2 of 4 iterations.
LIFT_SUITE = """
[suite]
name = "tiny-lift"
tasks = ["lift"]
algorithms = ["dppo"]
optimizers = ["adamw", "adapg"]
seeds = [0]

[budget]
n_iterations = {n_iterations}
n_envs = 2
n_steps = 10
eval_every = 2
n_eval_envs = 1

[optimizers.adamw]
weight_decay = 0.0

[optimizers.adapg]
lam = 0.9
omega = 1.5

[algorithms.dppo]
batch_size = 10
update_epochs = 2
critic_dims = [32, 32, 32]
"""


def test_a_lift_cell_resumes_from_its_checkpoint_to_the_uninterrupted_curve(tmp_path: Path):
    _, reference = tiny_cell(tmp_path / "ref", n_iterations=4, text=LIFT_SUITE)
    summary = run_cell(reference)
    curve = reference.curve()
    assert [r["iteration"] for r in curve] == [0, 2, 4]
    assert all(r["success_rate"] in (0.0, 1.0) and r["n_episodes"] == 1 for r in curve)
    assert summary["final_success_rate"] == curve[-1]["success_rate"]
    assert all(r["train_episodes"] == 0 for r in reference.iterations())  # episodes ran across iterations

    _, cell_dir = tiny_cell(tmp_path / "stopped", n_iterations=4, text=LIFT_SUITE)
    with failing_update(DPPO, 3), pytest.raises(FloatingPointError):
        run_cell(cell_dir)  # stops mid-episode, after the checkpoint of iteration 2
    summary = run_cell(cell_dir)
    assert [r["exact"] for r in summary["resumes"]] == [True]
    assert without_timing(cell_dir.curve()) == without_timing(curve)
    assert without_timing(cell_dir.iterations()) == without_timing(reference.iterations())


@pytest.mark.slow
def test_a_killed_lift_cell_resumes_to_the_uninterrupted_curve(tmp_path: Path):
    _, reference = tiny_cell(tmp_path / "ref", n_iterations=6, text=LIFT_SUITE)
    run_cell(reference)

    _, cell_dir = tiny_cell(tmp_path / "killed", n_iterations=6, text=LIFT_SUITE)
    kill_mid_run(cell_dir, timeout=300)
    assert cell_dir.status() == PARTIAL
    recorded = cell_dir.curve()

    summary = run_cell(cell_dir)
    assert cell_dir.status() == DONE
    assert [r["exact"] for r in summary["resumes"]] == [True]
    assert without_timing(cell_dir.curve()) == without_timing(reference.curve())
    assert without_timing(cell_dir.iterations()) == without_timing(reference.iterations())
    assert cell_dir.curve()[: len(recorded)] == recorded
