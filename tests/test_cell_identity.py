"""A cell's id is the hash of its resolved config; switches added later leave recorded ids alone.

Every committed result store must plan to the ids it holds, and setting an added switch must make
a new cell."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path
from typing import Any

import pytest

from adpo_bench import registry
from adpo_bench.algorithms.base import added_switch, build_config, config_to_dict
from adpo_bench.harness.plan import Cell, plan
from adpo_bench.harness.suite import ADDED_BUDGET_DEFAULTS, load_suite, parse_suite

from .helpers import TINY_SUITE

RESULTS = Path(__file__).parent.parent / "leaderboards" / "results"
# smoke's DPPO and DAWR cells were recorded before these plain fields (not added switches) existed, so
# they plan to new ids; their configs differ from today's in those fields only.
PLANNED_BEFORE = {
    ("smoke", "dppo"): {"reference_truncation_bootstrap": False},
    ("smoke", "dawr"): {"reference_critic_loss": False, "reference_td_bootstrap": False},
}


def _stored_config(store: Path, relpath: str) -> dict[str, Any]:
    config: dict[str, Any] = json.loads((store / relpath / "cell.json").read_text())["cell"]["config"]
    return config


@pytest.mark.parametrize("store", sorted(p.parent.name for p in RESULTS.glob("*/plan.json")))
def test_every_committed_cell_plans_to_the_id_it_was_recorded_under(store: str):
    recorded = json.loads((RESULTS / store / "plan.json").read_text())
    planned = {(c.algorithm, c.arm, c.task, c.seed): c for c in plan(load_suite(recorded["suite"]))}
    assert len(recorded["cells"]) == len(planned)
    for entry in recorded["cells"]:
        cell = planned[(entry["algorithm"], entry["arm"], entry["task"], entry["seed"])]
        missing = PLANNED_BEFORE.get((store, entry["algorithm"]))
        if missing is None:
            assert cell.cell_id == entry["cell_id"], entry["relpath"]
            continue
        stored = _stored_config(RESULTS / store, entry["relpath"])
        assert (
            Cell.from_record({**entry, "suite": store, "config": stored, "execution": {}}).cell_id == entry["cell_id"]
        )
        stored["algorithm"]["params"].update(missing)
        assert stored == cell.config, entry["relpath"]


@dataclasses.dataclass(frozen=True)
class _Config:
    rate: float = 0.1
    dims: tuple[int, ...] = (2, 3)
    later: bool = added_switch()


def test_an_added_switch_is_left_out_of_the_identity_only_at_its_default():
    assert config_to_dict(_Config()) == {"rate": 0.1, "dims": [2, 3]}
    assert config_to_dict(_Config(later=True)) == {"rate": 0.1, "dims": [2, 3], "later": True}
    assert config_to_dict(_Config(later=False)) == config_to_dict(_Config())


def _added_switches() -> list[tuple[str, str]]:
    return [
        (algorithm, f.name)
        for algorithm in ("dppo", "dipo", "idql", "dql", "qsm", "dawr")
        for f in dataclasses.fields(registry.algorithms.get(algorithm).Config)
        if f.metadata.get("identity_neutral_at_default")
    ]


def _tiny(algorithm: str, budget: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
    raw = tomllib.loads(TINY_SUITE.format(n_iterations=2))
    raw["suite"]["algorithms"] = [algorithm]
    raw["algorithms"] = {algorithm: params}
    raw["budget"].update(budget)
    return raw


def _ids(raw: dict[str, Any]) -> list[str]:
    return [c.cell_id for c in plan(parse_suite(raw))]


@pytest.mark.parametrize(("algorithm", "switch"), _added_switches())
def test_setting_an_added_switch_makes_a_new_cell_and_clearing_it_keeps_the_old(algorithm: str, switch: str):
    base = _ids(_tiny(algorithm, {}, {}))
    config = build_config(registry.algorithms.get(algorithm), {switch: True})
    assert config_to_dict(config)[switch] is True
    assert _ids(_tiny(algorithm, {}, {switch: False})) == base
    assert not set(_ids(_tiny(algorithm, {}, {switch: True}))) & set(base)


@pytest.mark.parametrize("key", sorted(ADDED_BUDGET_DEFAULTS))
def test_setting_an_added_budget_key_makes_a_new_cell_and_clearing_it_keeps_the_old(key: str):
    base = _ids(_tiny("dppo", {}, {}))
    default = ADDED_BUDGET_DEFAULTS[key]
    assert _ids(_tiny("dppo", {key: default}, {})) == base
    changed = plan(parse_suite(_tiny("dppo", {key: not default}, {})))
    assert changed[0].config["budget"][key] is (not default)
    assert not {c.cell_id for c in changed} & set(base)
