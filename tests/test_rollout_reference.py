"""What the rollout hands the algorithms at an episode's end, as the project has it and as the
reference's env stacks do (budget switch ``reference_time_limits``) and as the reference's IDQL and QSM
pass it on (their switch ``reference_obs_copy``)."""

from __future__ import annotations

from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from adpo_bench import registry
from adpo_bench.algorithms.base import Transition
from adpo_bench.harness.plan import plan, select
from adpo_bench.harness.rollout import EnvPool
from adpo_bench.harness.run_cell import CellRunner
from adpo_bench.harness.suite import load_suite
from adpo_bench.store.layout import ResultStore
from adpo_bench.tasks.base import Normalization
from adpo_bench.tasks.vector import GymChunkedVectorEnv

from .algorithms.helpers import make_algorithm

ACT_STEPS = 4
LIMIT = 8  # env steps: the limit ends the second chunk


class Counter(gym.Env):  # type: ignore[misc]
    """Observation: the steps taken so far; reward 1 a step; terminates at step ``fall_at`` if given."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, fall_at: int | None = None) -> None:
        self.fall_at, self.t = fall_at, 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        self.t += 1
        return np.full(1, self.t, np.float32), 1.0, self.t == self.fall_at, False, {}


class Chunked(gym.Wrapper):  # type: ignore[misc]
    """A chunk of ``ACT_STEPS`` actions per step, cut short where the episode ends."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACT_STEPS, 1), np.float32)

    def step(self, chunk: Any) -> tuple[Any, float, bool, bool, dict]:
        total, executed = 0.0, 0
        for action in chunk:
            obs, reward, terminated, truncated, _ = self.env.step(action)
            total, executed = total + reward, executed + 1
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, {"env_steps": executed}

    @property
    def simulator_state(self) -> dict[str, int]:
        return {"t": self.env.unwrapped.t, "elapsed": self.env.get_wrapper_attr("_elapsed_steps")}


def _make(fall_at: int | None) -> gym.Env:
    return Chunked(gym.wrappers.TimeLimit(Counter(fall_at), max_episode_steps=LIMIT))


def _vector(n_envs: int, seed: int | None, normalization: Normalization) -> GymChunkedVectorEnv:
    # env 0 runs into the limit; env 1 terminates on the limit's own step
    factories = [partial(_make, None), partial(_make, LIMIT)][:n_envs]
    return GymChunkedVectorEnv(factories, seed, normalization, act_steps=ACT_STEPS, max_episode_steps=LIMIT)


class Recorder:
    def __init__(self) -> None:
        self.seen: list[Transition] = []
        self.inputs: list[list[float]] = []

    def act(self, obs: torch.Tensor, *, deterministic: bool) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        self.inputs.append(obs[:, 0].tolist())
        return torch.zeros(obs.shape[0], ACT_STEPS, 1), {}

    def observe(self, transition: Transition) -> None:
        self.seen.append(transition)


def _record(n_steps: int, **switches: bool) -> Recorder:
    pool = EnvPool(_vector, 2, Normalization.identity(1, 1), **switches)
    pool.reset(0)
    recorder = Recorder()
    pool.collect(recorder, n_steps)
    pool.close()
    return recorder


def _flags(time_limits_terminal: bool) -> list[tuple[list[bool], list[bool]]]:
    recorder = _record(3, time_limits_terminal=time_limits_terminal)
    return [(t.terminated.tolist(), t.truncated.tolist()) for t in recorder.seen]


def test_gymnasium_reports_a_time_limit_as_a_truncation():
    # robomimic's stack under the reference's MultiStep says the same: terminated False, truncated True
    assert _flags(False) == [
        ([False, False], [False, False]),
        ([False, True], [True, True]),
        ([False] * 2, [False] * 2),
    ]


def test_the_references_gym_stack_reports_a_time_limit_as_terminal():
    # gym 0.22's TimeLimit: done = True, info["TimeLimit.truncated"] = not done; MultiStep passes on
    # terminated = done and truncated = that flag: (True, True) at the limit, (True, False) where the env
    # terminated on the limit's own step
    assert _flags(True) == [([False, False], [False, False]), ([True, True], [True, False]), ([False] * 2, [False] * 2)]


def test_only_the_locomotion_tasks_end_at_a_time_limit_as_terminal_in_the_reference():
    terminal = {name for name in registry.tasks.names() if registry.tasks.get(name).reference_time_limit_terminal}
    assert terminal == {"hopper", "walker2d", "halfcheetah"}


@pytest.mark.parametrize(("suite", "expected"), [("paper", True), ("paper-fixed", False)])
def test_paper_trains_hopper_with_the_references_time_limits_and_paper_fixed_does_not(
    tmp_path: Any, suite: str, expected: bool
):
    (cell,) = select(plan(load_suite(suite)), algorithms=["dppo"], arms=["adamw"], tasks=["hopper"], seeds=[0])
    runner = CellRunner(cell, ResultStore(tmp_path).cell_dir(suite, cell.relpath))
    try:
        assert runner.train_envs.time_limits_terminal is expected
        assert runner.eval_envs.time_limits_terminal is False
    finally:
        runner.close()


def _steps(recorder: Recorder) -> list[tuple[list[float], list[float], list[bool]]]:
    return [(t.obs[:, 0].tolist(), t.next_obs[:, 0].tolist(), t.terminated.tolist()) for t in recorder.seen]


def test_the_policy_acts_on_the_next_episodes_first_state_after_a_truncation():
    recorder = _record(4)
    assert recorder.inputs == [[0, 0], [4, 4], [0, 0], [4, 4]]  # the observation is the steps taken
    assert _steps(recorder)[2] == ([0, 0], [4, 4], [False, False])


def test_the_references_shallow_copy_acts_once_on_the_ended_episodes_final_state():
    # the reference writes info["final_obs"] of a truncated env into obs_venv.copy()["state"], which is
    # obs_venv's own array, and acts next on obs_venv: env 0 acts on its final state 8 from the new
    # episode's first state 0 and stores (8 -> 4) as non-terminal; env 1 terminated and acts on its reset
    recorder = _record(4, act_on_final_obs=True)
    assert recorder.inputs == [[0, 0], [4, 4], [8, 0], [4, 4]]
    assert _steps(recorder) == [
        ([0, 0], [4, 4], [False, False]),
        ([4, 4], [8, 8], [False, True]),
        ([8, 0], [4, 4], [False, False]),
        ([4, 4], [8, 8], [False, True]),
    ]


def test_with_the_gym_stacks_time_limits_the_shallow_copy_follows_the_references_truncated_flag():
    recorder = _record(3, act_on_final_obs=True, time_limits_terminal=True)
    assert recorder.inputs == [[0, 0], [4, 4], [8, 0]]
    assert _steps(recorder)[1:] == [([4, 4], [8, 8], [True, True]), ([8, 0], [4, 4], [False, False])]


def test_the_pool_continues_from_the_final_state_into_the_next_iteration():
    pool = EnvPool(_vector, 2, Normalization.identity(1, 1), act_on_final_obs=True)
    pool.reset(0)
    pool.collect(Recorder(), 2)
    state = pool.state()  # what a checkpoint keeps: a resumed cell acts on the final state too
    recorder = Recorder()
    pool.collect(recorder, 1)
    pool.close()
    assert recorder.inputs == [[8, 0]]
    assert state is not None and [o[:, 0].tolist() for o in state["obs"]] == [[8, 0]]
    assert state["envs"] == [{"envs": [{"t": 0, "elapsed": 0}, {"t": 0, "elapsed": 0}]}]


@pytest.mark.parametrize("algorithm", ["idql", "qsm"])
def test_idql_and_qsm_ask_for_the_final_state_under_their_switch(algorithm: str):
    cls = registry.algorithms.get(algorithm)
    for switch in (False, True):
        algo = make_algorithm(cls, {"reference_obs_copy": switch})
        assert algo.acts_on_final_obs is switch
    assert not make_algorithm(registry.algorithms.get("dppo"), {}).acts_on_final_obs
