"""Scripted experts for the Fetch tasks: the classic waypoint controllers, with per-episode variety.

Each expert reads the env's raw observation (:data:`adpo_bench.tasks.fetch.OBS_LAYOUT`: gripper
and object positions, the gripper's opening, the goal) and returns a raw action (gripper
displacement in units of 5 cm, gripper command +1 open / −1 close), clipped to [−1, 1].

* push: go to a point behind the object on the line from the goal through the object, raised
  first when it would have to pass over it, descend to the object's height, then push along
  the line towards the goal, steering back onto the line as the object turns away from it.
* pick-and-place: go above the object with the gripper open, descend, close, and carry it to
  the goal, which may be in the air; some grasps are fumbled (the gripper reopens and the
  expert goes back for the object).

An "operator" is drawn per episode: a gain (how briskly it moves), waypoint offsets, Gaussian
action noise and occasional pauses, so that behaviour cloning on the demonstrations is imperfect.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adpo_bench.tasks import fetch

APPROACH_HEIGHT = 0.06
PUSH_STANDOFF = 0.055
LINE_TOLERANCE = 0.03
GRASP_DEPTH = 0.005


@dataclass
class Operator:
    """One episode's manner of execution."""

    gain: float
    noise: float
    pause_prob: float
    offset: NDArray[np.float64]
    fumble: bool

    @staticmethod
    def draw(rng: np.random.Generator) -> Operator:
        skill = rng.choice(("better", "okay", "worse"), p=(0.4, 0.4, 0.2))
        gain, noise, pause = {"better": (14.0, 0.02, 0.0), "okay": (10.0, 0.05, 0.03), "worse": (7.0, 0.1, 0.06)}[
            str(skill)
        ]
        return Operator(
            gain=gain * rng.uniform(0.8, 1.2),
            noise=noise,
            pause_prob=pause,
            offset=rng.normal(0.0, 0.006, size=3),
            fumble=bool(rng.random() < 0.15),
        )


def _move(target: NDArray[np.float64], grip: NDArray[np.float64], gain: float) -> NDArray[np.float64]:
    return np.clip(gain * (target - grip), -1.0, 1.0)  # type: ignore[no-any-return]


class FetchExpert:
    """The base of both experts: the operator's noise and pauses around a task's waypoint logic."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.reset()

    def reset(self) -> None:
        """A new episode: a new operator, the first phase."""
        self.operator = Operator.draw(self.rng)

    def plan(self, parts: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        raise NotImplementedError

    def act(self, raw_obs: NDArray[Any]) -> NDArray[np.float64]:
        op = self.operator
        if self.rng.random() < op.pause_prob:
            return np.zeros(fetch.ACT_DIM)
        action = self.plan(fetch.split_observation(raw_obs))
        action[:3] += self.rng.normal(0.0, op.noise, size=3)
        return np.clip(action, -1.0, 1.0)  # type: ignore[no-any-return]


class PushExpert(FetchExpert):
    """Behind the object (raised), down to its height, then along the line through it to the goal."""

    def reset(self) -> None:
        super().reset()
        self.phase = "approach"

    def plan(self, parts: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        grip, obj, goal = parts["grip_pos"], parts["object_pos"], parts["desired_goal"] + self.operator.offset
        to_goal = goal[:2] - obj[:2]
        distance = float(np.linalg.norm(to_goal))
        action = np.zeros(fetch.ACT_DIM)
        action[3] = -1.0
        if distance < 0.01:
            return action
        heading = to_goal / distance
        behind = obj.copy()
        behind[:2] -= heading * PUSH_STANDOFF
        gain = self.operator.gain
        if self.phase == "approach":
            target = behind + np.array([0.0, 0.0, APPROACH_HEIGHT])
            if grip[2] < obj[2] + APPROACH_HEIGHT - 0.02:  # up first, or it sweeps the object off the table
                target[:2] = grip[:2]
            elif np.linalg.norm(grip[:2] - behind[:2]) < 0.015:
                self.phase = "descend"
        elif self.phase == "descend":
            target = behind
            if grip[2] < obj[2] + 0.01:
                self.phase = "push"
        else:
            offset = grip[:2] - obj[:2]
            across = float(np.linalg.norm(offset - (offset @ heading) * heading))
            if across > LINE_TOLERANCE or float(offset @ heading) > 0.0:
                self.phase = "approach"  # the object turned away: go round again
            target = np.array([*(goal[:2] - heading * (PUSH_STANDOFF - 0.015)), obj[2]])
            gain *= 0.6
        action[:3] = _move(target, grip, gain)
        return action


class PickAndPlaceExpert(FetchExpert):
    """Above the object with the gripper open, down, close, carry it to the goal; some grasps are fumbled."""

    def reset(self) -> None:
        super().reset()
        self.phase = "above"
        self.closing_steps = 0
        self.fumbled = False

    def plan(self, parts: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        grip, obj, goal = parts["grip_pos"], parts["object_pos"], parts["desired_goal"] + self.operator.offset
        action = np.zeros(fetch.ACT_DIM)
        gain = self.operator.gain
        if self.phase == "above":
            target, action[3] = obj + np.array([0.0, 0.0, APPROACH_HEIGHT]), 1.0
            if np.linalg.norm(grip[:2] - obj[:2]) < 0.015:
                self.phase = "descend"
        elif self.phase == "descend":
            target, action[3] = obj - np.array([0.0, 0.0, GRASP_DEPTH]), 1.0
            if np.linalg.norm(grip[:2] - obj[:2]) > 0.025:
                self.phase = "above"
            elif grip[2] < obj[2] + 0.008:
                self.phase, self.closing_steps = "close", 0
        elif self.phase == "close":
            target, action[3] = grip, -1.0
            self.closing_steps += 1
            if self.closing_steps >= 2:
                self.phase = "carry"
        else:
            target, action[3] = goal + (grip - obj), -1.0
            if np.linalg.norm(grip - obj) > 0.03:
                self.phase = "above"  # dropped it
            elif self.operator.fumble and not self.fumbled and obj[2] > fetch.TABLE_HEIGHT + 0.06:
                self.fumbled = True  # lets go once in the air and has to pick it up again
                target, action[3] = grip, 1.0
        action[:3] = _move(target, grip, gain)
        return action


EXPERTS: dict[str, type[FetchExpert]] = {"fetch-push": PushExpert, "fetch-pick-and-place": PickAndPlaceExpert}


@dataclass
class ExpertEpisode:
    observations: list[NDArray[np.float64]]  # raw, flattened: T + 1 of them
    actions: list[NDArray[np.float32]]
    rewards: list[float]
    success: bool  # the env's is_success at the last step


def rollout_episode(env: Any, expert: FetchExpert, env_seed: int) -> ExpertEpisode:
    """One whole episode of ``expert`` (already reset for it) in the raw env, reset with ``env_seed``."""
    raw, _ = env.reset(seed=env_seed)
    episode = ExpertEpisode([fetch.flatten_observation(raw)], [], [], False)
    info: dict[str, Any] = {}
    for _ in range(fetch.EPISODE_STEPS):
        action = expert.act(episode.observations[-1]).astype(np.float32)
        raw, reward, _, _, info = env.step(action)
        episode.observations.append(fetch.flatten_observation(raw))
        episode.actions.append(action)
        episode.rewards.append(float(reward))
    episode.success = bool(info["is_success"])
    return episode


def expert_success(task: str, *, episodes: int = 50, seed: int = 0) -> dict[str, Any]:
    """Run the task's expert for ``episodes`` episodes in the raw env (episode ``i`` reset with seed
    ``seed + i``, the operators drawn from one generator seeded ``seed``); its success rate."""
    env = fetch.make_raw_env(task)
    expert = EXPERTS[task](np.random.default_rng(seed))
    successes = []
    for episode in range(episodes):
        expert.reset()
        successes.append(rollout_episode(env, expert, seed + episode).success)
    env.close()
    return {"task": task, "episodes": episodes, "success_rate": float(np.mean(successes))}
