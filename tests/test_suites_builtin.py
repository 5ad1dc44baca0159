"""Every built-in suite resolves; the cluster-scale ones start a real cell."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from adpo_bench.harness.plan import plan, select
from adpo_bench.harness.run_cell import prepare_cell
from adpo_bench.harness.suite import builtin_suites, load_suite
from adpo_bench.store.layout import PENDING, ResultStore


@pytest.mark.parametrize("name", sorted(builtin_suites()))
def test_builtin_suite_resolves(name: str):
    suite = load_suite(name)
    cells = plan(suite)
    assert len(cells) == len(suite.tasks) * len(suite.algorithms) * len(suite.arms) * len(suite.seeds)
    assert len({c.cell_id for c in cells}) == len(cells)


def test_paper_suite_uses_the_studys_omega_per_method_and_task():
    cells = {(c.algorithm, c.task): c for c in plan(load_suite("paper")) if c.arm == "adapg" and c.seed == 0}
    assert cells[("dppo", "hopper")].config["optimizers"]["actor"]["hyperparameters"]["omega"] == 1.2
    assert cells[("dql", "halfcheetah")].config["optimizers"]["actor"]["hyperparameters"]["omega"] == 0.6
    assert cells[("dipo", "walker2d")].config["optimizers"]["actor"]["hyperparameters"]["eps"] == 1e-11
    assert cells[("dppo", "hopper")].config["budget"]["n_envs"] == 40


@pytest.mark.slow
def test_paper_suite_starts(tmp_path: Path):
    suite = load_suite("paper")
    (cell,) = select(plan(suite), algorithms=["dppo"], arms=["adapg"], tasks=["hopper"], seeds=[0])
    cell_dir = ResultStore(tmp_path).cell_dir(suite.name, cell.relpath)
    prepare_cell(cell_dir, cell)
    assert cell_dir.status() == PENDING
    proc = subprocess.Popen(
        [sys.executable, "-m", "adpo_bench", "cell", "run", str(cell_dir.path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.time() + 600
        while time.time() < deadline and not cell_dir.curve() and proc.poll() is None:
            time.sleep(1)
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        assert cell_dir.curve()[0]["n_episodes"] == 40  # the pre-trained policy's evaluation is recorded
    finally:
        proc.kill()
        proc.wait()
