"""What the rollout hands the algorithms at an episode's end, as the project has it and as the
reference's env stacks do (budget switch ``reference_time_limits``)."""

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


def _make(fall_at: int | None) -> gym.Env:
    return Chunked(gym.wrappers.TimeLimit(Counter(fall_at), max_episode_steps=LIMIT))


def _vector(n_envs: int, seed: int | None, normalization: Normalization) -> GymChunkedVectorEnv:
    # env 0 runs into the limit; env 1 terminates on the limit's own step
    factories = [partial(_make, None), partial(_make, LIMIT)][:n_envs]
    return GymChunkedVectorEnv(factories, seed, normalization, act_steps=ACT_STEPS, max_episode_steps=LIMIT)


class Recorder:
    def __init__(self) -> None:
        self.seen: list[Transition] = []

    def act(self, obs: torch.Tensor, *, deterministic: bool) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        return torch.zeros(obs.shape[0], ACT_STEPS, 1), {}

    def observe(self, transition: Transition) -> None:
        self.seen.append(transition)


def _flags(time_limits_terminal: bool) -> list[tuple[list[bool], list[bool]]]:
    pool = EnvPool(_vector, 2, Normalization.identity(1, 1), time_limits_terminal=time_limits_terminal)
    pool.reset(0)
    recorder = Recorder()
    pool.collect(recorder, 3)
    pool.close()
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
