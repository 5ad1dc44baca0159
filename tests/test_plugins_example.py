"""The example plugin in plugins/: its declared entry points reach the registries and its suite plans."""

from __future__ import annotations

import tomllib
from pathlib import Path

import torch

from adpo_bench import registry
from adpo_bench.harness.plan import plan
from adpo_bench.harness.run_cell import optimizer_factory
from adpo_bench.harness.suite import load_suite

from .helpers import make_distribution

EXAMPLE = Path(__file__).resolve().parents[1] / "plugins" / "adpo-bench-example"


def _install_example(root: Path) -> None:
    """What ``pip install`` makes of the example: its dist-info (entry points from its pyproject) and code."""
    project = tomllib.loads((EXAMPLE / "pyproject.toml").read_text())["project"]
    make_distribution(root, project["name"], project["entry-points"])
    (root / "adpo_bench_example").symlink_to(EXAMPLE / "src" / "adpo_bench_example")


def test_example_plugin_optimizers_are_registered_and_step(plugin_root: Path):
    _install_example(plugin_root)
    registry.optimizers.refresh()
    assert registry.optimizers.distribution("radam") == "adpo-bench-example"
    assert registry.optimizers.distribution("sgd-nesterov") == "adpo-bench-example"
    make = optimizer_factory(
        {
            "actor": {"optimizer": "sgd-nesterov", "hyperparameters": {"momentum": 0.5}},
            "critic": {"optimizer": "radam", "hyperparameters": {}},
        }
    )
    p = torch.nn.Parameter(torch.ones(2))
    sgd = make("actor", [p], 0.1)
    assert isinstance(sgd, torch.optim.SGD) and sgd.param_groups[0]["nesterov"]
    p.grad = torch.ones(2)
    sgd.step()
    # Nesterov's first step: buf = g, update = g + momentum * buf = 1.5 g
    assert torch.allclose(p.detach(), torch.full((2,), 1.0 - 0.1 * 1.5))
    assert isinstance(make("critic", [torch.nn.Parameter(torch.ones(1))], 1e-3), torch.optim.RAdam)


def test_example_plugin_suite_plans_radam_against_adamw(plugin_root: Path):
    _install_example(plugin_root)
    registry.optimizers.refresh()
    cells = plan(load_suite(str(EXAMPLE / "radam-smoke.toml")))
    assert {c.arm for c in cells} == {"adamw", "radam"} and len(cells) == 10
    radam = next(c for c in cells if c.arm == "radam")
    assert radam.config["optimizers"]["actor"]["optimizer"] == "radam"
    assert radam.config["optimizers"]["critic"]["optimizer"] == "adamw"
