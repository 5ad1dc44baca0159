"""On the fast task, fine-tuning ends clearly above the pre-trained policy: DPPO with each optimizer on one
seed in the default run, every method of the smoke suite on 3 seeds in the slow one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from adpo_bench.cli import main
from adpo_bench.harness.suite import load_suite
from adpo_bench.report.collect import SuiteResults, collect
from adpo_bench.store.layout import ResultStore

SEEDS = ["0", "1", "2"]
MIN_MEAN_GAIN = 0.08  # in normalised score; the pre-trained policy scores about 0.57
SMOKE = load_suite("smoke")


def run_smoke(results: Path, boards: Path, *selection: str) -> SuiteResults:
    code = main(
        [
            "run",
            "--suite",
            "smoke",
            *selection,
            "--results",
            str(results),
            "--leaderboards",
            str(boards),
            "--workers",
            "2",
            "--quiet",
        ]
    )
    assert code == 0
    return collect(ResultStore(results), "smoke")


@pytest.fixture(scope="module")
def smoke_results(tmp_path_factory: pytest.TempPathFactory) -> SuiteResults:
    return run_smoke(
        tmp_path_factory.mktemp("smoke-results"), tmp_path_factory.mktemp("smoke-boards"), "--all", "--seeds", *SEEDS
    )


def test_dppo_with_each_optimizer_clearly_improves_on_the_pretrained_policy(tmp_path: Path):
    results = run_smoke(tmp_path / "results", tmp_path / "boards", "--algorithm", "dppo", "--seeds", "1")
    for arm in SMOKE.arms:
        (cell,) = results.select(task="reach", algorithm="dppo", arm=arm)
        assert cell.final - cell.pretrained >= MIN_MEAN_GAIN, (arm, cell.pretrained, cell.final)


@pytest.mark.slow
@pytest.mark.parametrize("arm", SMOKE.arms)
@pytest.mark.parametrize("algorithm", SMOKE.algorithms)
def test_fine_tuning_clearly_improves_on_the_pretrained_policy(smoke_results: SuiteResults, algorithm: str, arm: str):
    cells = smoke_results.select(task="reach", algorithm=algorithm, arm=arm)
    assert len(cells) == len(SEEDS)
    gains = [c.final - c.pretrained for c in cells]
    assert all(g > 0 for g in gains), gains
    assert np.mean(gains) >= MIN_MEAN_GAIN, gains
