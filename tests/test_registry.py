"""The registries through real entry points: a throwaway dist-info on sys.path, as a plugin would ship."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest
import torch

from adpo_bench import registry
from adpo_bench.harness.run_cell import optimizer_factory
from adpo_bench.registry import Registry, RegistryError

from .helpers import make_distribution


def fresh(group: str) -> Registry:
    return Registry("optimizer", group)


def test_builtins_come_through_entry_points():
    assert {"adamw", "adapg"} <= set(registry.optimizers.names())
    assert registry.optimizers.distribution("adapg") == "adpo-bench"
    assert "dppo" in registry.algorithms.names() and "reach" in registry.tasks.names()


def test_third_party_optimizer_entry_point_is_a_plugin_with_no_glue(plugin_root: Path):
    make_distribution(plugin_root, "sgd-plugin", {"adpo_bench.optimizers": {"sgd": "torch.optim:SGD"}})
    registry.optimizers.refresh()
    assert registry.optimizers.distribution("sgd") == "sgd-plugin"
    make = optimizer_factory({"actor": {"optimizer": "sgd", "hyperparameters": {"momentum": 0.0}}})
    p = torch.nn.Parameter(torch.ones(2))
    opt = make("actor", [p], 0.5)
    assert isinstance(opt, torch.optim.SGD)
    p.grad = torch.ones(2)
    opt.step()
    assert torch.equal(p.detach(), torch.full((2,), 0.5))


def test_broken_plugin_is_reported_and_does_not_break_the_rest(plugin_root: Path):
    make_distribution(
        plugin_root,
        "broken-dist",
        {"adpo_bench.optimizers": {"broken": "broken_dist_plugin:Opt"}},
        module_source="raise ImportError('no such backend')\n",
    )
    registry.optimizers.refresh()
    assert "broken" in registry.optimizers.names()
    with pytest.raises(
        RegistryError, match=r"'broken' from distribution 'broken-dist' failed to load.*no such backend"
    ):
        registry.optimizers.get("broken")
    assert registry.optimizers.get("adapg").__name__ == "ADAPG"
    assert "broken" in registry.optimizers.problems()


def test_two_distributions_claiming_one_name_is_an_error_naming_both(plugin_root: Path):
    group = "adpo_bench.test_duplicates"
    make_distribution(plugin_root / "a", "alpha-dist", {group: {"same": "torch.optim:SGD"}})
    make_distribution(plugin_root / "b", "beta-dist", {group: {"same": "torch.optim:Adam"}})
    sys.path[:0] = [str(plugin_root / "a"), str(plugin_root / "b")]
    try:
        importlib.invalidate_caches()
        reg = fresh(group)
        with pytest.raises(RegistryError, match="alpha-dist.*beta-dist|beta-dist.*alpha-dist"):
            reg.get("same")
    finally:
        sys.path[:2] = []


def test_unknown_name_gets_did_you_mean():
    with pytest.raises(RegistryError, match="did you mean 'adapg'"):
        registry.optimizers.get("adapj")


def test_autoload_switch_keeps_only_this_projects_entry_points(plugin_root: Path, monkeypatch: pytest.MonkeyPatch):
    make_distribution(plugin_root, "sgd-plugin", {"adpo_bench.optimizers": {"sgd": "torch.optim:SGD"}})
    monkeypatch.setenv("ADPO_BENCH_DISABLE_PLUGIN_AUTOLOAD", "1")
    registry.optimizers.refresh()
    assert "sgd" not in registry.optimizers.names()
    assert "adapg" in registry.optimizers.names()


def test_in_process_registration_and_validation():
    reg = Registry("optimizer", "adpo_bench.test_empty_group", validate=registry._require_callable)
    reg.register("sgd", torch.optim.SGD)
    assert reg.get("sgd") is torch.optim.SGD and reg.distribution("sgd") == "<in-process>"
    with pytest.raises(RegistryError, match="already registered"):
        reg.register("sgd", torch.optim.Adam)
    with pytest.raises(TypeError, match="callable"):
        reg.register("bad", 3)
    with pytest.raises(TypeError, match="TaskSpec"):
        registry.tasks.register("not-a-task", object())


def test_loading_is_lazy(plugin_root: Path):
    make_distribution(
        plugin_root,
        "lazy-dist",
        {"adpo_bench.optimizers": {"lazy": "lazy_dist_plugin:make"}},
        module_source="import sys\nsys.modules[__name__].imported = True\nmake = None\n",
    )
    registry.optimizers.refresh()
    assert "lazy" in registry.optimizers.names()
    assert "lazy_dist_plugin" not in sys.modules


def test_a_plugin_that_exits_as_it_is_imported_is_one_more_broken_plugin(plugin_root: Path, tmp_path: Path, capsys):
    from adpo_bench.cli import main

    from .helpers import write_suite

    make_distribution(
        plugin_root,
        "exiting-dist",
        {"adpo_bench.optimizers": {"exiting": "exiting_dist_plugin:Opt"}},
        module_source="import sys\nsys.exit(3)\n",
    )
    registry.optimizers.refresh()
    with pytest.raises(
        RegistryError, match=r"'exiting' from distribution 'exiting-dist' failed to load.*sys.exit\(3\)"
    ):
        registry.optimizers.get("exiting")
    assert main(["list", "optimizers"]) == 0
    out = capsys.readouterr().out
    assert "adapg" in out and "exiting" in out and "[unusable: " in out and "sys.exit(3)" in out
    assert main(["check", "optimizers:exiting"]) == 1
    assert "sys.exit(3)" in capsys.readouterr().out
    suite = str(write_suite(tmp_path / "work", n_iterations=2))
    args = ["run", "--suite", suite, "--optimizer", "adamw", "--seeds", "0", "--results", str(tmp_path / "r")]
    assert main([*args, "--quiet", "--no-leaderboard"]) == 0
    assert "ran 1" in capsys.readouterr().out
