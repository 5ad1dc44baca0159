"""A change of an optimizer's or algorithm's arithmetic without a version bump fails here.

Each built-in optimizer and algorithm runs a fixed tiny case; its numbers are recorded in
tests/golden/maths.json under the item's current version. A changed result under the same version
means stored cells of the old arithmetic would be reused for the new one: bump the item's
``version`` (it then enters the cell ids) and record the new version's numbers with
``ADPO_BENCH_RECORD_MATHS=1 pytest tests/test_maths_versions.py`` (earlier versions' entries stay).
The tolerance absorbs float rounding across CPU kinds; a change of the maths moves these far more.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest
import torch

from adpo_bench import conformance, registry
from adpo_bench.contracts import optimizer_version
from adpo_bench.harness.plan import plan
from adpo_bench.harness.suite import parse_suite

GOLDEN = Path(__file__).parent / "golden" / "maths.json"
OPTIMIZERS = ("adamw", "adapg")
ALGORITHMS = ("dppo", "dipo", "idql", "dql", "qsm", "dawr")
OPTIMIZER_CASES: dict[str, list[dict[str, Any]]] = {
    "adamw": [{"lr": 1e-2}, {"lr": 1e-2, "weight_decay": 0.1}],
    "adapg": [{"lr": 1e-2}, {"lr": 1e-2, "omega": 1.2, "lam": 0.5}, {"lr": 1e-2, "bias_correction": True}],
}
RTOL, ATOL = 1e-3, 1e-4


def optimizer_numbers(name: str) -> list[list[float]]:
    out = []
    for hyperparameters in OPTIMIZER_CASES[name]:
        generator = torch.Generator().manual_seed(0)
        params = [
            torch.randn(3, 4, generator=generator, requires_grad=True),
            torch.randn(5, generator=generator, requires_grad=True),
        ]
        optimizer = registry.optimizers.get(name)(params, **hyperparameters)
        for _ in range(6):
            for p in params:
                p.grad = torch.randn(p.shape, generator=generator)
            optimizer.step()
        out.append([round(float(v), 9) for p in params for v in p.detach().flatten()[:6]])
    return out


def algorithm_numbers(name: str) -> dict[str, float]:
    cls = registry.algorithms.get(name)
    algo = conformance._build_algorithm(cls, conformance._small_policy())
    conformance._seed_everything(1)
    conformance._iteration(algo, 0, seed=11)
    last = conformance.ALGORITHM_BUDGET["n_iterations"] - 1
    conformance._seed_everything(2)
    metrics = conformance._iteration(algo, last, seed=22)
    return {k: round(float(v), 9) for k, v in sorted(metrics.items())}


def _versions() -> dict[str, int]:
    out = {name: optimizer_version(registry.optimizers.get(name)) for name in OPTIMIZERS}
    out |= {name: registry.algorithms.get(name).version for name in ALGORITHMS}
    return out


def _recorded() -> dict[str, dict[str, Any]]:
    return json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}


@pytest.mark.parametrize("name", [*OPTIMIZERS, *ALGORITHMS])
def test_the_maths_equals_the_numbers_recorded_for_its_version(name: str) -> None:
    numbers = optimizer_numbers(name) if name in OPTIMIZERS else algorithm_numbers(name)
    version = str(_versions()[name])
    recorded = _recorded()
    if os.environ.get("ADPO_BENCH_RECORD_MATHS") and version not in recorded.get(name, {}):
        recorded.setdefault(name, {})[version] = numbers
        GOLDEN.write_text(json.dumps(recorded, indent=1, sort_keys=True) + "\n")
    assert version in recorded.get(name, {}), (
        f"{name} version {version} has no recorded numbers: record them (see this file's docstring)"
    )
    expected = recorded[name][version]
    if isinstance(numbers, dict):
        assert sorted(numbers) == sorted(expected), f"{name}: its metrics changed under version {version}"
        pairs = [(numbers[k], expected[k]) for k in sorted(numbers)]
    else:
        pairs = [(a, b) for row, old in zip(numbers, expected, strict=True) for a, b in zip(row, old, strict=True)]
    for got, want in pairs:
        assert got == pytest.approx(want, rel=RTOL, abs=ATOL), (
            f"{name}'s arithmetic changed under version {version}: bump its version (this file's docstring)"
        )


def test_an_optimizer_version_enters_the_cell_id_from_version_two(monkeypatch: pytest.MonkeyPatch) -> None:
    raw = {
        "suite": {
            "name": "v",
            "tasks": ["reach"],
            "algorithms": ["dppo"],
            "optimizers": ["adamw", "adapg"],
            "seeds": 1,
        },
        "budget": {"n_iterations": 1, "n_envs": 2, "n_steps": 2, "eval_every": 1, "n_eval_envs": 2},
    }
    before = {c.arm: c for c in plan(parse_suite(raw))}
    assert "version" not in before["adapg"].config["optimizers"]["actor"]  # version 1: the ids recorded before versions
    adapg = registry.optimizers.get("adapg")
    monkeypatch.setattr(adapg, "version", 2)
    after = {c.arm: c for c in plan(parse_suite(raw))}
    assert after["adapg"].config["optimizers"]["actor"]["version"] == 2
    assert after["adapg"].cell_id != before["adapg"].cell_id and after["adamw"].cell_id == before["adamw"].cell_id
