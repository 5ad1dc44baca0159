"""Every example plugin in plugins/, installed as pip would (its dist-info from its pyproject, its package on
sys.path), passes `adpo-bench check`, and a cell planned from them records where each item came from."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from adpo_bench import conformance, registry
from adpo_bench.harness.plan import plan, select
from adpo_bench.harness.suite import load_suite
from adpo_bench.store.provenance import provenance

PLUGINS = Path(__file__).resolve().parents[1] / "plugins"
EXAMPLES = ["adpo-bench-example", "adpo-bench-drwr", "adpo-bench-pendulum", "adpo-bench-imported"]
ITEMS = [
    ("adpo-bench-example", "optimizers", "lion"),
    ("adpo-bench-example", "optimizers", "radam"),
    ("adpo-bench-example", "optimizers", "sgd-nesterov"),
    ("adpo-bench-drwr", "algorithms", "drwr"),
    ("adpo-bench-pendulum", "tasks", "pendulum"),
    ("adpo-bench-pendulum", "checkpoints", "pendulum-medium-bc"),
    ("adpo-bench-imported", "checkpoints", "reach-dppo-import"),
]


def _install(root: Path, plugin: str) -> None:
    """What ``pip install`` leaves: ``<name>-<version>.dist-info`` (name normalised as in a wheel) and the package."""
    project = tomllib.loads((PLUGINS / plugin / "pyproject.toml").read_text())["project"]
    dist_info = root / plugin / f"{project['name'].replace('-', '_')}-{project['version']}.dist-info"
    dist_info.mkdir(parents=True)
    (dist_info / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: {project['version']}\n"
    )
    lines = []
    for group, entries in project["entry-points"].items():
        lines += [f"[{group}]", *(f"{k} = {v}" for k, v in entries.items())]
    (dist_info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    for package in (PLUGINS / plugin / "src").iterdir():
        if (package / "__init__.py").exists():  # the package, not an egg-info a local editable install left
            (root / plugin / package.name).symlink_to(package)


@pytest.fixture
def examples(plugin_root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for plugin in EXAMPLES:
        _install(plugin_root, plugin)
        monkeypatch.syspath_prepend(str(plugin_root / plugin))
    for reg in registry.ALL.values():
        reg.refresh()


def test_every_example_entry_point_is_listed_in_this_test():
    declared = set()
    for plugin in EXAMPLES:
        groups = tomllib.loads((PLUGINS / plugin / "pyproject.toml").read_text())["project"]["entry-points"]
        declared |= {
            (plugin, group.removeprefix("adpo_bench."), name) for group, names in groups.items() for name in names
        }
    assert declared == set(ITEMS)


@pytest.mark.usefixtures("examples")
@pytest.mark.parametrize("plugin,kind,name", ITEMS, ids=[f"{k}:{n}" for _, k, n in ITEMS])
def test_example_plugin_items_pass_their_contracts(plugin: str, kind: str, name: str):
    assert registry.ALL[kind].distribution(name) == plugin
    result = conformance.check(kind, name)
    assert result.status == conformance.OK, result.line()


@pytest.mark.usefixtures("examples")
def test_a_cell_records_each_plugins_distribution_version_and_entry_point():
    (cell,) = select(plan(load_suite(str(PLUGINS / "adpo-bench-drwr" / "drwr-smoke.toml"))), arms=["adapg"], seeds=[0])
    plugins = provenance(cell)["plugins"]
    assert plugins["algorithm"] == {
        "name": "drwr",
        "distribution": "adpo-bench-drwr",
        "version": "0.1.0",  # the installed distribution's version, from its pyproject
        "entry_point": "adpo_bench_drwr:DRWR",
    }
    assert (
        plugins["task"]["distribution"] == "adpo-bench"
        and plugins["task"]["entry_point"] == "adpo_bench.tasks.reach:REACH"
    )
    (pendulum,) = select(
        plan(load_suite(str(PLUGINS / "adpo-bench-pendulum" / "pendulum-smoke.toml"))), arms=["adamw"], seeds=[0]
    )
    record = provenance(pendulum)["plugins"]
    assert record["task"]["distribution"] == record["checkpoint"]["distribution"] == "adpo-bench-pendulum"
    assert {o["name"]: o["distribution"] for o in record["optimizers"]} == {"adamw": "adpo-bench"}
