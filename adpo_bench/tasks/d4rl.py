"""Gymnasium-Robotics tasks with D4RL data on Minari: ``kitchen`` (Franka Kitchen), Adroit's ``pen`` and ``door``.

Beyond the study. These tasks pre-train from the D4RL data sets Minari hosts, which a user
downloads once (``adpo-bench data fetch D4RL/kitchen/mixed-v2``; needs ``minari[hf]`` and the
network); no checkpoint ships for them, because none could be made here honestly without the data.

* ``kitchen``: ``FrankaKitchen-v1`` with the tasks of D4RL's ``kitchen-mixed`` and ``-partial``
  (microwave, kettle, bottom burner, light switch). Observation: the env's ``observation`` entry
  (59: robot joint positions and velocities, then the objects'); the per-task goals are fixed and
  left out. Action 9. Reward: the number of sub-tasks completed in the step; the episode ends when
  all four are done (a success) or after 280 steps. Scored as D4RL does, return / 4.
* ``pen``: ``AdroitHandPen-v1``, obs 45, act 24, 100 steps (D4RL's horizon for pen);
  ``door``: ``AdroitHandDoor-v1``, obs 39, act 28, 200 steps. Dense rewards, scored against D4RL's
  random and expert returns; an episode succeeds when the env reports success in more than 20
  (pen) / 25 (door) of its steps, the criterion of DAPG's evaluation that D4RL inherited.

All are normalised with the data's min/max and chunked by 4 like the other tasks. Each env's
``simulator_state`` adds to MuJoCo's integration state what the env keeps outside it (the kitchen's
remaining tasks and robot noise generator, the pen's target orientation and the door's position,
which live in the model), so a resumed cell continues exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from adpo_bench.specs import TaskSpec
from adpo_bench.tasks.base import RESIDUAL_512_PRETRAIN, Normalization
from adpo_bench.tasks.gymnasium_robotics import (
    RoboticsVectorEnv,
    SelectObservation,
    make_robotics_env,
    robotics_missing,
)
from adpo_bench.tasks.mujoco import ChunkedActionWrapper

ACT_STEPS = 4
KITCHEN_TASKS = ("microwave", "kettle", "bottom burner", "light switch")


@dataclass(frozen=True)
class D4RLTask:
    name: str
    env_id: str
    obs_dim: int
    act_dim: int
    episode_steps: int
    dataset: str
    score_min: float
    score_max: float
    success_steps: int = 0  # Adroit: success needs more than this many successful steps


# Reference returns: D4RL's REF_MIN_SCORE / REF_MAX_SCORE (random and expert policies; kitchen 0 and 4 tasks).
D4RL_TASKS: dict[str, D4RLTask] = {
    "kitchen": D4RLTask("kitchen", "FrankaKitchen-v1", 59, 9, 280, "D4RL/kitchen/mixed-v2", 0.0, 4.0),
    "pen": D4RLTask("pen", "AdroitHandPen-v1", 45, 24, 100, "D4RL/pen/cloned-v2", 96.262799, 3076.8331, 20),
    "door": D4RLTask("door", "AdroitHandDoor-v1", 39, 28, 200, "D4RL/door/cloned-v2", -56.512833, 2880.5693, 25),
}


class KitchenChunkedEnv(ChunkedActionWrapper):
    """Franka Kitchen with the kitchen-mixed tasks; success: all of them done."""

    keeps_stale_kinematics = True

    def __init__(self, normalization: Normalization, act_steps: int = ACT_STEPS):
        spec = D4RL_TASKS["kitchen"]
        env = make_robotics_env(spec.env_id, spec.episode_steps, tasks_to_complete=list(KITCHEN_TASKS))
        super().__init__(SelectObservation(env, ("observation",)), normalization, act_steps)

    def episode_success(self, info: dict[str, Any]) -> bool | None:
        return len(info["episode_task_completions"]) == len(KITCHEN_TASKS)

    def extra_state(self) -> dict[str, Any]:
        base: Any = self.env.unwrapped
        return {
            "tasks_to_complete": sorted(base.tasks_to_complete),
            "episode_task_completions": list(base.episode_task_completions),
            "step_task_completions": list(base.step_task_completions),
            "robot_rng": base.robot_env.np_random.bit_generator.state,
            "last_robot_qpos": np.array(base.robot_env._last_robot_qpos),  # its velocity limiter reads it
        }

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        base: Any = self.env.unwrapped
        base.tasks_to_complete = set(state["tasks_to_complete"])
        base.episode_task_completions = list(state["episode_task_completions"])
        base.step_task_completions = list(state["step_task_completions"])
        base.robot_env.np_random.bit_generator.state = state["robot_rng"]
        base.robot_env._last_robot_qpos = np.array(state["last_robot_qpos"])


# What an Adroit env draws at reset outside MuJoCo's state: a model field (name, index attribute of the
# env) and attributes of the env computed from it.
ADROIT_MODEL_FIELDS: dict[str, tuple[str, str]] = {
    "pen": ("body_quat", "target_obj_body_id"),
    "door": ("body_pos", "door_body_id"),
}
ADROIT_RESET_ATTRIBUTES: dict[str, tuple[str, ...]] = {"pen": ("pen_length", "tar_length"), "door": ()}


class AdroitChunkedEnv(ChunkedActionWrapper):
    """An Adroit hand task; success: the env's per-step success in more than ``success_steps`` steps."""

    keeps_stale_kinematics = True

    def __init__(self, task: str, normalization: Normalization, act_steps: int = ACT_STEPS):
        self.d4rl = D4RL_TASKS[task]
        self.model_field = ADROIT_MODEL_FIELDS[task]
        self.reset_attributes = ADROIT_RESET_ATTRIBUTES[task]
        super().__init__(make_robotics_env(self.d4rl.env_id, self.d4rl.episode_steps), normalization, act_steps)
        self.successful_steps = 0

    def start_episode(self) -> None:
        self.successful_steps = 0

    def track(self, info: dict[str, Any]) -> None:
        self.successful_steps += int(bool(info["success"]))

    def episode_success(self, info: dict[str, Any]) -> bool | None:
        return self.successful_steps > self.d4rl.success_steps

    def _field(self) -> Any:
        base: Any = self.env.unwrapped
        field, index = self.model_field
        return getattr(base.model, field), getattr(base, index)

    def extra_state(self) -> dict[str, Any]:
        values, index = self._field()
        base: Any = self.env.unwrapped
        return {
            "model_field": np.array(values[index], dtype=np.float64),
            "reset_attributes": {name: float(getattr(base, name)) for name in self.reset_attributes},
            "successful_steps": self.successful_steps,
        }

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        values, index = self._field()
        values[index] = np.asarray(state["model_field"], dtype=np.float64)
        for name, value in state["reset_attributes"].items():
            setattr(self.env.unwrapped, name, value)
        self.successful_steps = int(state["successful_steps"])


def _factory(task: str) -> Any:
    return KitchenChunkedEnv if task == "kitchen" else partial(AdroitChunkedEnv, task)


def _spec(task: str, description: str) -> TaskSpec:
    spec = D4RL_TASKS[task]
    return TaskSpec(
        name=task,
        version=1,
        family="d4rl",
        obs_dim=spec.obs_dim,
        act_dim=spec.act_dim,
        act_steps=ACT_STEPS,
        max_episode_steps=spec.episode_steps,
        make_env=partial(
            RoboticsVectorEnv, task, _factory(task), act_steps=ACT_STEPS, max_episode_steps=spec.episode_steps
        ),
        gamma=0.99,
        score_min=spec.score_min,
        score_max=spec.score_max,
        has_success=True,
        default_checkpoint=f"{task}-d4rl-bc",
        dataset=spec.dataset,
        pretrain={**RESIDUAL_512_PRETRAIN, "n_updates": 50_000},
        description=description,
        unavailable=robotics_missing,
    )


KITCHEN = _spec(
    "kitchen",
    "Gymnasium-Robotics FrankaKitchen-v1, kitchen-mixed tasks (obs 59, act 9), D4RL score; data D4RL/kitchen/mixed-v2 "
    "(download); beyond the study",
)
PEN = _spec(
    "pen",
    "Gymnasium-Robotics AdroitHandPen-v1 (obs 45, act 24), D4RL score; data D4RL/pen/cloned-v2 (download); "
    "beyond the study",
)
DOOR = _spec(
    "door",
    "Gymnasium-Robotics AdroitHandDoor-v1 (obs 39, act 28), D4RL score; data D4RL/door/cloned-v2 (download); "
    "beyond the study",
)
TASKS: dict[str, TaskSpec] = {spec.name: spec for spec in (KITCHEN, PEN, DOOR)}
