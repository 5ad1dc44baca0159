"""Gymnasium-Robotics' Fetch tasks: ``fetch-push`` and ``fetch-pick-and-place`` (FetchPush-v4, FetchPickAndPlace-v4).

Beyond the study's six tasks. The goal-conditioned dict observation is flattened into one vector
of 28 numbers (:data:`OBS_LAYOUT`): the env's ``observation`` (25) followed by its
``desired_goal`` (3); ``achieved_goal`` is the object's position, already in ``observation``,
and is dropped. Actions are the env's 4 numbers (gripper displacement, 5 cm per unit, and the
gripper command). Both are normalised with the data set's min/max like every other task,
actions come in chunks of 4, episodes run to the env's 50-step limit (13 chunks, the last one 2
steps), the reward is the env's sparse one (−1 for each env step the object is more than 5 cm
from the goal, 0 otherwise) summed over the chunk, and an episode succeeds when the env's own
``is_success`` holds at its last step (the usual Fetch metric).

gymnasium-robotics is an optional dependency (``pip install 'adpo-bench[robotics]'``); its import
notice is swallowed. An env's ``simulator_state`` is MuJoCo's integration state (mocap target
included), the goal, the time-limit counter and the reset RNG, so a resumed cell continues exactly.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from adpo_bench.specs import TaskSpec
from adpo_bench.tasks.base import RESIDUAL_512_PRETRAIN, Normalization
from adpo_bench.tasks.gymnasium_robotics import (
    RoboticsVectorEnv,
    SelectObservation,
    make_robotics_env,
    robotics_missing,
)
from adpo_bench.tasks.mujoco import ChunkedActionWrapper

ENV_IDS: dict[str, str] = {"fetch-push": "FetchPush-v4", "fetch-pick-and-place": "FetchPickAndPlace-v4"}
OBS_KEYS = ("observation", "desired_goal")
OBS_LAYOUT: tuple[tuple[str, int], ...] = (
    ("grip_pos", 3),
    ("object_pos", 3),
    ("object_rel_pos", 3),
    ("gripper_state", 2),
    ("object_rot", 3),
    ("object_velp", 3),
    ("object_velr", 3),
    ("grip_velp", 3),
    ("gripper_vel", 2),
    ("desired_goal", 3),
)
OBS_DIM = sum(size for _, size in OBS_LAYOUT)
ACT_DIM = 4
ACT_STEPS = 4
EPISODE_STEPS = 50
TABLE_HEIGHT = 0.4


def flatten_observation(raw: dict[str, NDArray[Any]]) -> NDArray[np.float64]:
    return np.concatenate([np.asarray(raw[key], dtype=np.float64) for key in OBS_KEYS])


def split_observation(flat: NDArray[Any]) -> dict[str, NDArray[np.float64]]:
    """The named parts of a flattened (raw, not normalised) observation."""
    parts, start = {}, 0
    for key, size in OBS_LAYOUT:
        parts[key] = np.asarray(flat[start : start + size], dtype=np.float64)
        start += size
    return parts


def make_raw_env(task: str) -> gym.Env:
    """The task's Gymnasium env with its dict observation (what the scripted experts drive)."""
    return make_robotics_env(ENV_IDS[task], EPISODE_STEPS)


class FetchChunkedEnv(ChunkedActionWrapper):
    """One Fetch env, observation flattened; success is the env's ``is_success`` at the episode's last step."""

    keeps_stale_kinematics = True

    def __init__(self, task: str, normalization: Normalization, act_steps: int = ACT_STEPS):
        super().__init__(SelectObservation(make_raw_env(task), OBS_KEYS), normalization, act_steps)

    def episode_success(self, info: dict[str, Any]) -> bool | None:
        return bool(info["is_success"])

    def extra_state(self) -> dict[str, Any]:
        base: Any = self.env.unwrapped
        return {"goal": np.asarray(base.goal, dtype=np.float64).copy()}

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        base: Any = self.env.unwrapped
        base.goal = np.asarray(state["goal"], dtype=np.float64).copy()


# The numbers of updates leave room for fine-tuning (the README has the pre-trained success rates).
def _spec(task: str, description: str, n_updates: int) -> TaskSpec:
    return TaskSpec(
        name=task,
        version=1,
        family="robotics",
        obs_dim=OBS_DIM,
        act_dim=ACT_DIM,
        act_steps=ACT_STEPS,
        max_episode_steps=EPISODE_STEPS,
        make_env=partial(
            RoboticsVectorEnv,
            task,
            partial(FetchChunkedEnv, task),
            act_steps=ACT_STEPS,
            max_episode_steps=EPISODE_STEPS,
        ),
        gamma=0.99,
        has_success=True,
        default_checkpoint=f"{task}-expert-bc",
        dataset=f"adpo_bench/{task}/expert-v0",
        score_metric="success_rate",
        pretrain={**RESIDUAL_512_PRETRAIN, "n_updates": n_updates},
        description=description,
        unavailable=robotics_missing,
    )


FETCH_PUSH = _spec(
    "fetch-push",
    "Gymnasium-Robotics FetchPush-v4 (obs 25 + goal 3, act 4), sparse, success rate, 50 env steps; beyond the study",
    15_000,
)
FETCH_PICK_AND_PLACE = _spec(
    "fetch-pick-and-place",
    "Gymnasium-Robotics FetchPickAndPlace-v4 (obs 25 + goal 3, act 4), sparse, success rate, 50 env steps; "
    "beyond the study",
    5_000,
)
TASKS: dict[str, TaskSpec] = {spec.name: spec for spec in (FETCH_PUSH, FETCH_PICK_AND_PLACE)}
