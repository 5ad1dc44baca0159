"""Every built-in suite resolves; `paper` holds the reference's settings and the study's omega, number for
number, with every reference switch on; `paper-fixed` differs from it only in those switches; the
cluster-scale suite starts a real cell."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from adpo_bench import registry
from adpo_bench.algorithms.common import grad_steps_per_iteration
from adpo_bench.harness.plan import plan, select
from adpo_bench.harness.run_cell import prepare_cell
from adpo_bench.harness.suite import ADDED_BUDGET_DEFAULTS, BUDGET_DEFAULTS, builtin_suites, load_suite
from adpo_bench.store.layout import PENDING, ResultStore


@pytest.fixture
def d4rl_checkpoints() -> Iterator[None]:
    """Stand-ins for the checkpoints a user makes from the D4RL data (planning reads only their record)."""
    from adpo_bench.tasks.d4rl import TASKS as D4RL

    stand_in = registry.checkpoints.get("reach-medium-bc")
    for task, spec in D4RL.items():
        name = spec.default_checkpoint
        assert name is not None
        registry.checkpoints.register(name, dataclasses.replace(stand_in, name=name, task=task), override=True)
    yield
    for spec in D4RL.values():
        registry.checkpoints.unregister(str(spec.default_checkpoint))


@pytest.mark.parametrize("name", sorted(builtin_suites()))
def test_builtin_suite_resolves(name: str, d4rl_checkpoints: None):
    suite = load_suite(name)
    cells = plan(suite)
    assert len(cells) == len(suite.tasks) * len(suite.algorithms) * len(suite.arms) * len(suite.seeds)
    assert len({c.cell_id for c in cells}) == len(cells)


# --- the study's settings, written out from reference-implementation.md §3, §5, §6 and study.md ---------
GYM = ("hopper", "walker2d", "halfcheetah")
ROBOMIMIC = ("lift", "can", "square")
ALGORITHMS = ("dppo", "dipo", "idql", "dql", "qsm", "dawr")
VAL_FREQ = 10  # every 10th reference iteration, itr 0 included, evaluates and does not train
ACT_STEPS = 4


def training_iterations(reference_iterations: int) -> int:
    """How many of the reference's iterations 0 .. n − 1 train (the others are evaluations)."""
    return sum(1 for itr in range(reference_iterations) if itr % VAL_FREQ)


# (n_envs, n_steps, n_train_itr of DPPO, n_train_itr of the baselines): §6.1, §6.2 (v0.5)
REFERENCE_BUDGETS = {
    **{task: (40, 500, 1000, 1000) for task in GYM},
    "lift": (50, 300, 300, 300),
    "can": (50, 300, 300, 300),
    "square": (50, 400, 500, 300),
}
# n_critic_warmup_itr in reference iterations: §6.1 (gym) and §6.2 (robomimic; DIPO 5 / 2 / 2)
REFERENCE_WARMUPS = {
    "gym": {"dppo": 0, "dipo": 5, "idql": 5, "dql": 5, "qsm": 5, "dawr": 0},
    "lift": {"dppo": 2, "dipo": 5, "idql": 5, "dql": 5, "qsm": 5, "dawr": 2},
    "can": {"dppo": 2, "dipo": 2, "idql": 5, "dql": 5, "qsm": 5, "dawr": 2},
    "square": {"dppo": 2, "dipo": 2, "idql": 5, "dql": 5, "qsm": 5, "dawr": 2},
}
# §6.1 with §5's per-algorithm details (warm-ups apart)
GYM_SETTINGS: dict[str, dict[str, Any]] = {
    "dppo": {
        "actor_lr": 1e-4,
        "critic_lr": 1e-3,
        "batch_size": 5000,
        "update_epochs": 5,
        "ft_denoising_steps": 10,
        "clip_ploss_coef": 0.01,
        "clip_ploss_coef_base": 0.01,
        "clip_ploss_coef_rate": 3.0,
        "gamma_denoising": 0.99,
        "gae_lambda": 0.95,
        "vf_coef": 0.5,
        "target_kl": 1.0,
        "reward_scale_running": True,
    },
    "dipo": {
        "actor_lr": 1e-4,
        "critic_lr": 1e-3,
        "action_lr": 1e-4,
        "batch_size": 1000,
        "replay_ratio": 64,
        "buffer_size": 1_000_000,
        "scale_reward_factor": 0.01,
        "target_ema_rate": 0.005,
        "action_gradient_steps": 10,
        "min_sampling_denoising_std": 0.1,
        "randn_clip_value": 3.0,
    },
    "idql": {
        "actor_lr": 1e-4,
        "critic_q_lr": 1e-3,
        "critic_v_lr": 1e-3,
        "critic_tau": 0.001,
        "expectile": 0.8,
        "num_sample": 20,
        "use_expectile_exploration": True,
        "exploration_weight": 0.7,
        "batch_size": 1000,
        "replay_ratio": 128,
        "buffer_size": 25000,
        "scale_reward_factor": 0.01,
    },
    "dql": {
        "actor_lr": 1e-4,
        "critic_lr": 1e-3,
        "batch_size": 1000,
        "replay_ratio": 16,
        "buffer_size": 1_000_000,
        "scale_reward_factor": 0.01,
        "target_ema_rate": 0.005,
        "eta": 1.0,
        "min_sampling_denoising_std": 0.1,
        "randn_clip_value": 3.0,
    },
    "qsm": {
        "actor_lr": 1e-4,
        "critic_lr": 1e-3,
        "batch_size": 1000,
        "replay_ratio": 16,
        "buffer_size": 25000,
        "scale_reward_factor": 0.01,
        "critic_tau": 0.005,
        "q_grad_coeff": 10.0,
        "min_sampling_denoising_std": 0.1,
        "randn_clip_value": 3.0,
    },
    "dawr": {
        "actor_lr": 1e-4,
        "critic_lr": 1e-3,
        "batch_size": 1000,
        "replay_ratio": 64,
        "critic_update_ratio": 4,
        "buffer_size": 5000,
        "beta": 10.0,
        "max_adv_weight": 100.0,
        "scale_reward_factor": 0.01,
        "td_lambda": 0.95,
        "td_alpha": 0.95,
    },
}
# §6.2 (v0.5): what robomimic changes; γ = 0.999 comes from the task
ROBOMIMIC_CHANGES: dict[str, dict[str, Any]] = {
    "dppo": {"actor_lr": 1e-5, "batch_size": 7500, "update_epochs": 10, "clip_ploss_coef_base": 0.001},
    "dipo": {"actor_lr": 1e-5, "replay_ratio": 16, "scale_reward_factor": 1.0},
    "idql": {"actor_lr": 1e-5, "num_sample": 10, "buffer_size": 5000, "scale_reward_factor": 1.0},
    "dql": {"actor_lr": 1e-5, "scale_reward_factor": 1.0},
    "qsm": {"actor_lr": 1e-5, "buffer_size": 5000, "scale_reward_factor": 1.0},
    "dawr": {"actor_lr": 1e-5, "buffer_size": 3000, "scale_reward_factor": 1.0},
}
SQUARE_CHANGES = {"dppo": {"batch_size": 10000}}
# study.md, Table 2
OMEGA = {
    "hopper": {"dppo": 1.2, "dipo": 1.5, "idql": 0.8, "dql": 1.0, "qsm": 1.2, "dawr": 1.2},
    "halfcheetah": {"dppo": 0.8, "dipo": 1.2, "idql": 0.8, "dql": 0.6, "qsm": 0.8, "dawr": 1.2},
    "walker2d": {"dppo": 1.5, "dipo": 1.5, "idql": 1.2, "dql": 1.0, "qsm": 1.0, "dawr": 1.5},
    "can": {"dppo": 1.5, "dipo": 1.0, "idql": 1.0, "dql": 1.0, "qsm": 1.0, "dawr": 1.0},
    "lift": {"dppo": 1.5, "dipo": 1.5, "idql": 1.5, "dql": 1.5, "qsm": 1.2, "dawr": 1.5},
    "square": {"dppo": 1.5, "dipo": 1.5, "idql": 1.5, "dql": 1.5, "qsm": 1.5, "dawr": 1.2},
}
# §5's table: actor grad steps per iteration (gym / can), DAWR's critic 320 on gym; DPPO v0.5: 20 / 20
REFERENCE_GRAD_STEPS = {
    "dppo": (20, 20),
    "dipo": (1280, 240),
    "idql": (2560, 1920),
    "dawr": (1280, 960),
    "qsm": (320, 240),
    "dql": (320, 240),
}
# §3: total training env steps (v0.5)
REFERENCE_ENV_STEPS = {"gym": 72_000_000, "lift": 16_200_000, "can": 16_200_000, "square": 36_000_000}

# Settings that reproduce the reference where the project departs from it (README, "Deviations"): every
# boolean Config field named reference_* plus the switches named otherwise. DIPO's two are reproduced on
# purpose (they default to the reference and stay on in paper-fixed); the others are fixes, off by default.
NAMED_FIX_SWITCHES = {"dql": {"bc_on_own_samples"}}
REPRODUCED_ON_PURPOSE = {"dipo": {"act_with_target", "write_back_guided_actions"}}
# DAWR's TD(λ) discount: the reference's td_values default, 0.99, which its agent never overrides
PAPER_ONLY = {"dawr": {"gamma": 0.99}}
# the rollout's reference switches (budget keys), off by default; a cell's budget leaves them out at default
BUDGET_SWITCHES = {key for key in ADDED_BUDGET_DEFAULTS if key.startswith("reference_")}


def fix_switches(algorithm: str) -> set[str]:
    fields = dataclasses.fields(registry.algorithms.get(algorithm).Config)
    prefixed = {f.name for f in fields if f.name.startswith("reference_")}
    return prefixed | NAMED_FIX_SWITCHES.get(algorithm, set())


def family(task: str) -> str:
    return "gym" if task in GYM else task


def expected_algorithm(algorithm: str, task: str, *, reference: bool) -> dict[str, Any]:
    settings = dict(GYM_SETTINGS[algorithm])
    if task in ROBOMIMIC:
        settings.update(ROBOMIMIC_CHANGES[algorithm])
    if task == "square":
        settings.update(SQUARE_CHANGES.get(algorithm, {}))
    settings["n_critic_warmup_itr"] = training_iterations(REFERENCE_WARMUPS[family(task)][algorithm])
    settings.update({switch: reference for switch in fix_switches(algorithm)})
    settings.update({switch: True for switch in REPRODUCED_ON_PURPOSE.get(algorithm, set())})
    if reference:
        settings.update(PAPER_ONLY.get(algorithm, {}))
    return settings


def expected_budget(algorithm: str, task: str, *, reference: bool) -> dict[str, Any]:
    n_envs, n_steps, dppo_itr, baseline_itr = REFERENCE_BUDGETS[task]
    reference_itr = dppo_itr if algorithm == "dppo" else baseline_itr
    return {
        **BUDGET_DEFAULTS,
        "n_iterations": training_iterations(reference_itr),
        "n_envs": n_envs,
        "n_steps": n_steps,
        "eval_every": VAL_FREQ - 1,
        "n_eval_envs": n_envs,
        **({switch: True for switch in BUDGET_SWITCHES} if reference else {}),
    }


def expected_optimizers(algorithm: str, task: str) -> dict[str, dict[str, Any]]:
    return {
        "adamw": {"optimizer": "adamw", "weight_decay": 0.0},
        "adapg": {"optimizer": "adapg", "roles": ["actor"], "lam": 0.9, "eps": 1e-11, "omega": OMEGA[task][algorithm]},
    }


def test_the_mapping_of_reference_iterations_to_training_iterations():
    assert training_iterations(1000) == 900 and training_iterations(300) == 270 and training_iterations(500) == 450
    # a warm-up of 5 reference iterations: itr 0 evaluates, itrs 1-4 train the critic, the actor steps from itr 5
    assert [training_iterations(w) for w in (0, 2, 5)] == [0, 1, 4]


@pytest.mark.parametrize("name", ["paper", "paper-fixed"])
def test_paper_suites_hold_the_reference_settings_and_the_studys_omega(name: str):
    suite = load_suite(name)
    reference = name == "paper"
    assert suite.name == name
    assert suite.tasks == [*GYM, *ROBOMIMIC] and sorted(suite.algorithms) == sorted(ALGORITHMS)
    assert suite.arms == ["adamw", "adapg"] and suite.baseline == "adamw"
    assert suite.seeds == list(range(10))  # what decides the study's effects (`adpo-bench power paper`)
    assert suite.task_tables == {}  # every task starts from its registered default checkpoint
    for task in suite.tasks:
        for algorithm in suite.algorithms:
            for arm in suite.arms:
                settings = suite.resolved(algorithm, task, arm)
                where = f"{name}: {algorithm} on {task}, arm {arm}"
                assert settings["algorithm"] == expected_algorithm(algorithm, task, reference=reference), where
                assert settings["budget"] == expected_budget(algorithm, task, reference=reference), where
                assert settings["optimizers"] == expected_optimizers(algorithm, task), where
                assert settings["task"] == {}, where


def test_paper_gives_the_references_grad_steps_and_env_steps():
    suite = load_suite("paper")
    for algorithm in ALGORITHMS:
        for task, column in (("hopper", 0), ("can", 1)):
            settings = suite.resolved(algorithm, task, "adapg")
            budget, params = settings["budget"], settings["algorithm"]
            transitions = budget["n_envs"] * budget["n_steps"]
            if algorithm == "dppo":
                steps = transitions // params["batch_size"] * params["update_epochs"]
            else:
                steps = grad_steps_per_iteration(
                    budget["n_steps"], budget["n_envs"], params["batch_size"], params["replay_ratio"]
                )
            assert steps == REFERENCE_GRAD_STEPS[algorithm][column], (algorithm, task)
            if algorithm == "dawr" and task == "hopper":
                assert steps // params["critic_update_ratio"] == 320
    for task in suite.tasks:
        budget = suite.resolved("dppo", task, "adamw")["budget"]
        env_steps = budget["n_iterations"] * budget["n_envs"] * budget["n_steps"] * ACT_STEPS
        assert env_steps == REFERENCE_ENV_STEPS[family(task)], task


def test_paper_sets_every_reference_switch_of_every_algorithm_and_paper_fixed_none():
    builtin = [name for name in registry.algorithms.names() if registry.algorithms.distribution(name) == "adpo-bench"]
    paper, fixed = load_suite("paper"), load_suite("paper-fixed")
    assert sorted(builtin) == sorted(paper.algorithms) == sorted(fixed.algorithms)
    noise = "reference_initial_noise"
    assert {a: fix_switches(a) for a in paper.algorithms} == {
        "dppo": {"reference_truncation_bootstrap", "reference_reward_scaler", noise},
        "dipo": {noise},
        "dawr": {"reference_critic_loss", "reference_critic_sampling", "reference_td_bootstrap", noise},
        "dql": {"bc_on_own_samples", noise},
        "idql": {"reference_obs_copy", noise},
        "qsm": {"reference_obs_copy", noise},
    }
    assert BUDGET_SWITCHES == {"reference_time_limits"}
    for algorithm in paper.algorithms:
        defaults = {f.name: f.default for f in dataclasses.fields(registry.algorithms.get(algorithm).Config)}
        for switch in fix_switches(algorithm):
            assert defaults[switch] is False, f"{algorithm}.{switch}: a fix is the default"
        for switch in REPRODUCED_ON_PURPOSE.get(algorithm, set()):
            assert defaults[switch] is True
        for task in paper.tasks:
            in_paper = paper.resolved(algorithm, task, "adapg")["algorithm"]
            in_fixed = fixed.resolved(algorithm, task, "adapg")["algorithm"]
            for switch in fix_switches(algorithm):
                assert in_paper.get(switch) is True, f"paper does not set {algorithm}.{switch} on {task}"
                assert in_fixed.get(switch) is False, f"paper-fixed does not clear {algorithm}.{switch} on {task}"
            budgets = (
                paper.resolved(algorithm, task, "adapg")["budget"],
                fixed.resolved(algorithm, task, "adapg")["budget"],
            )
            for switch in BUDGET_SWITCHES:
                assert ADDED_BUDGET_DEFAULTS[switch] is False, f"budget.{switch}: a fix is the default"
                assert budgets[0].get(switch) is True, f"paper does not set budget.{switch} for {algorithm} on {task}"
                assert switch not in budgets[1], f"paper-fixed sets budget.{switch} for {algorithm} on {task}"


def test_paper_fixed_differs_from_paper_only_in_the_reference_switches():
    paper, fixed = load_suite("paper"), load_suite("paper-fixed")
    assert (fixed.tasks, fixed.algorithms, fixed.arms, fixed.seeds) == (
        paper.tasks,
        paper.algorithms,
        paper.arms,
        paper.seeds,
    )
    for task in paper.tasks:
        for algorithm in paper.algorithms:
            drop = fix_switches(algorithm) | set(PAPER_ONLY.get(algorithm, {}))
            for arm in paper.arms:
                a, b = paper.resolved(algorithm, task, arm), fixed.resolved(algorithm, task, arm)
                for settings in (a, b):
                    settings["algorithm"] = {k: v for k, v in settings["algorithm"].items() if k not in drop}
                    settings["budget"] = {k: v for k, v in settings["budget"].items() if k not in BUDGET_SWITCHES}
                assert a == b, (algorithm, task, arm)


@pytest.mark.slow
def test_paper_suite_starts(tmp_path: Path):
    suite = dataclasses.replace(load_suite("paper"), tasks=["hopper"])
    (cell,) = select(plan(suite), algorithms=["dppo"], arms=["adapg"], tasks=["hopper"], seeds=[0])
    assert cell.config["budget"]["n_iterations"] == 900
    assert cell.config["algorithm"]["params"]["reference_truncation_bootstrap"] is True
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
