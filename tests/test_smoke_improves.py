"""On the fast task, every method of the smoke suite ends clearly above its pre-trained policy."""

from __future__ import annotations

import numpy as np
import pytest

from adpo_bench.cli import main
from adpo_bench.harness.suite import load_suite
from adpo_bench.report.collect import SuiteResults, collect
from adpo_bench.store.layout import ResultStore

SEEDS = ["0", "1", "2"]
MIN_MEAN_GAIN = 0.08  # in normalised score; the pre-trained policy scores about 0.57
SMOKE = load_suite("smoke")


@pytest.fixture(scope="module")
def smoke_results(tmp_path_factory: pytest.TempPathFactory) -> SuiteResults:
    results = tmp_path_factory.mktemp("smoke-results")
    boards = tmp_path_factory.mktemp("smoke-boards")
    code = main(
        [
            "run",
            "--all",
            "--suite",
            "smoke",
            "--seeds",
            *SEEDS,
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


@pytest.mark.parametrize("arm", SMOKE.arms)
@pytest.mark.parametrize("algorithm", SMOKE.algorithms)
def test_fine_tuning_clearly_improves_on_the_pretrained_policy(smoke_results: SuiteResults, algorithm: str, arm: str):
    cells = smoke_results.select(task="reach", algorithm=algorithm, arm=arm)
    assert len(cells) == len(SEEDS)
    gains = [c.final - c.pretrained for c in cells]
    assert all(g > 0 for g in gains), gains
    assert np.mean(gains) >= MIN_MEAN_GAIN, gains
