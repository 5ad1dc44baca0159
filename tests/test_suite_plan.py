"""Suites resolve into cells whose ids follow their config; bad suites give one clear error."""

from __future__ import annotations

import pytest

from adpo_bench.harness.plan import plan, select
from adpo_bench.harness.suite import SuiteError, load_suite, parse_suite

BASE = {
    "suite": {"name": "t", "tasks": ["reach"], "algorithms": ["dppo"], "optimizers": ["adamw", "adapg"], "seeds": 2},
    "optimizers": {"adamw": {"weight_decay": 0.0}, "adapg": {"omega": 1.2}},
}


def _raw(**changes):
    raw = {k: (dict(v) if isinstance(v, dict) else v) for k, v in BASE.items()}
    raw.update(changes)
    return raw


def test_cells_cover_the_product_and_roles_default_to_actor():
    cells = plan(parse_suite(_raw()))
    assert [(c.arm, c.seed) for c in cells] == [("adamw", 0), ("adamw", 1), ("adapg", 0), ("adapg", 1)]
    adapg = cells[2].config["optimizers"]
    assert adapg["actor"] == {"optimizer": "adapg", "hyperparameters": {"omega": 1.2}}
    assert adapg["critic"] == {"optimizer": "adamw", "hyperparameters": {"weight_decay": 0.0}}
    assert cells[0].config["optimizers"]["actor"]["optimizer"] == "adamw"
    assert len({c.cell_id for c in cells}) == 4


def test_roles_all_replaces_every_optimizer():
    raw = _raw(optimizers={"adamw": {}, "adapg": {"roles": "all"}})
    adapg = [c for c in plan(parse_suite(raw)) if c.arm == "adapg"][0]
    assert {e["optimizer"] for e in adapg.config["optimizers"].values()} == {"adapg"}


def test_a_changed_hyperparameter_makes_a_new_cell_and_execution_does_not():
    base = {c.relpath: c.cell_id for c in plan(parse_suite(_raw()))}
    changed = plan(parse_suite(_raw(optimizers={"adamw": {"weight_decay": 0.0}, "adapg": {"omega": 1.3}})))
    assert [c.cell_id for c in changed if c.arm == "adamw"] == [v for k, v in base.items() if "/adamw/" in k]
    assert all(c.cell_id not in base.values() for c in changed if c.arm == "adapg")
    faster = plan(parse_suite(_raw(execution={"env_workers": 1})))
    assert [c.cell_id for c in faster] == list(base.values())


def test_overrides_apply_to_matching_cells_only():
    raw = _raw(
        overrides=[
            {
                "algorithm": "dppo",
                "optimizer": "adapg",
                "budget": {"n_iterations": 7},
                "algorithms": {"dppo": {"actor_lr": 5e-4}},
            }
        ]
    )
    cells = plan(parse_suite(raw))
    by_arm = {c.arm: c for c in cells if c.seed == 0}
    assert by_arm["adapg"].config["budget"]["n_iterations"] == 7
    assert by_arm["adapg"].config["algorithm"]["params"]["actor_lr"] == 5e-4
    assert by_arm["adamw"].config["budget"]["n_iterations"] != 7
    assert by_arm["adamw"].config["algorithm"]["params"]["actor_lr"] == 1e-4


def test_select_filters_and_rejects_names_not_in_the_suite():
    cells = plan(parse_suite(_raw()))
    assert len(select(cells, arms=["adapg"], seeds=[1])) == 1
    with pytest.raises(SuiteError, match="not in this suite"):
        select(cells, tasks=["hopper"])


@pytest.mark.parametrize(
    "raw, message",
    [
        ({"budget": {"n_iterations": 3}}, "missing \\[suite\\]"),
        (_raw(budget={"n_iteration": 3}), "unknown key.*n_iteration"),
        (_raw(budget={"n_iterations": 0}), "positive integer"),
        (_raw(suite={**BASE["suite"], "baseline": "sgd"}), "baseline 'sgd'"),
        (_raw(suite={**BASE["suite"], "seeds": "three"}), "seeds"),
        (_raw(algorithms={"dppo": {"actor_lrr": 1e-3}}), "did you mean 'actor_lr'"),
        (_raw(optimizers={"adamw": {}, "adapg": {"roles": ["policy"]}}), "role"),
    ],
)
def test_bad_suites_are_refused_with_a_clear_message(raw, message):
    with pytest.raises(SuiteError, match=message):
        plan(parse_suite(raw))


def test_builtin_smoke_suite_resolves():
    cells = plan(load_suite("smoke"))
    assert {c.algorithm for c in cells} >= {"dppo"} and {c.arm for c in cells} == {"adamw", "adapg"}


def test_invalid_toml_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[suite\nname = 1\n")
    with pytest.raises(SuiteError, match="not valid TOML"):
        load_suite(str(bad))
    with pytest.raises(SuiteError, match="unknown suite"):
        load_suite("no-such-suite")


def test_a_sweep_makes_one_arm_per_value_and_keeps_overrides_of_the_swept_arm():
    raw = _raw(
        sweep={"arm": "adapg", "parameter": "eps", "values": [1e-8, 1e-11]},
        overrides=[{"task": "reach", "optimizers": {"adapg": {"omega": 1.4}}}],
    )
    suite = parse_suite(raw)
    assert suite.arms == ["adamw", "adapg-eps1e-08", "adapg-eps1e-11"]
    assert suite.sweep == {
        "arm": "adapg",
        "parameter": "eps",
        "arms": {"adapg-eps1e-08": 1e-8, "adapg-eps1e-11": 1e-11},
    }
    cells = [c for c in plan(suite) if c.seed == 0]
    actor = {c.arm: c.config["optimizers"]["actor"] for c in cells}
    assert actor["adapg-eps1e-08"] == {"optimizer": "adapg", "hyperparameters": {"eps": 1e-8, "omega": 1.4}}
    assert actor["adapg-eps1e-11"]["hyperparameters"]["eps"] == 1e-11
    assert actor["adamw"]["optimizer"] == "adamw"


def test_a_sweep_may_not_be_overridden_on_its_own_parameter():
    raw = _raw(
        sweep={"arm": "adapg", "parameter": "omega", "values": [0.8, 1.2]},
        overrides=[{"task": "reach", "optimizers": {"adapg": {"omega": 1.4}}}],
    )
    with pytest.raises(SuiteError, match="swept parameter 'omega'"):
        parse_suite(raw)
    with pytest.raises(SuiteError, match="non-baseline"):
        parse_suite(_raw(sweep={"arm": "adamw", "parameter": "lr", "values": [1e-3]}))
