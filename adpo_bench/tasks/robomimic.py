"""The robomimic manipulation tasks: ``lift``, ``can``, ``square`` (robosuite, state-based, Panda + OSC_POSE).

As in the DPPO reference's robomimic configs: observations are the 19/23/23 numbers of
:mod:`adpo_bench.tasks.robosuite_sim` normalised with the data set's min/max, actions 7-D
normalised likewise, chunks of 4 actions, episodes that run to their time limit (300 / 300 /
400 env steps; robosuite's env is never done by itself), sparse reward (1 per env step in
which the task's success condition holds, summed over the chunk), γ = 0.999 per chunk, and an
episode counts as a success when some chunk had all its steps successful (the reference's
``best_reward_threshold_for_success = 1`` on the chunk reward divided by the chunk length).

Each env's robosuite model is built once with a construction seed fixed by its position in
the vector env (Lift draws its cube's size at construction), and the envs reset softly
(``hard_reset=False``, as the reference sets it); an episode's randomness comes from the seed of
the reset. The full simulator state (:func:`~adpo_bench.tasks.robosuite_sim.get_sim_state`)
plus the episode's step count and best chunk is the env's ``simulator_state``, so a resumed cell
continues its episodes exactly.
"""

from __future__ import annotations

import importlib.util
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from adpo_bench.specs import TaskSpec
from adpo_bench.tasks import robosuite_sim
from adpo_bench.tasks.base import RESIDUAL_512_PRETRAIN, FloatArray, Normalization
from adpo_bench.tasks.robosuite_sim import LAYOUTS, ManipulationLayout
from adpo_bench.tasks.vector import GymChunkedVectorEnv, Vectorization

ACT_DIM = 7
ACT_STEPS = 4
GAMMA = 0.999
SUCCESS_THRESHOLD = 1.0
CONSTRUCTION_SEED = 10_000


class RobomimicChunkedEnv(gym.Env):  # type: ignore[misc]
    """One robomimic env, normalised and stepped one action chunk at a time."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        task: str,
        normalization: Normalization,
        act_steps: int = ACT_STEPS,
        max_episode_steps: int | None = None,
        construction_seed: int = CONSTRUCTION_SEED,
    ) -> None:
        self.layout: ManipulationLayout = LAYOUTS[task]
        self.raw = robosuite_sim.make_raw_env(task, seed=construction_seed)
        self.normalization = normalization
        self.act_steps = act_steps
        self.max_episode_steps = max_episode_steps or self.layout.horizon
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.layout.obs_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (act_steps, ACT_DIM), np.float32)
        self._t = 0
        self._best_chunk = 0.0

    def _obs(self) -> FloatArray:
        return self.normalization.normalize_obs(robosuite_sim.observation(self.raw, self.layout))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[FloatArray, dict]:
        del options
        if seed is not None:
            robosuite_sim.seed_env(self.raw, seed)
        self.raw.reset()
        self._t = 0
        self._best_chunk = 0.0
        return self._obs(), {}

    def raw_actions(self, chunk: NDArray[Any]) -> NDArray[np.float64]:
        """The robosuite actions a normalised chunk stands for (robosuite's bounds are [-1, 1])."""
        actions = self.normalization.unnormalize_action(np.clip(np.asarray(chunk, dtype=np.float64), -1.0, 1.0))
        return np.clip(actions, -1.0, 1.0)  # type: ignore[no-any-return]

    def step(self, chunk: NDArray[Any]) -> tuple[FloatArray, float, bool, bool, dict]:
        total = 0.0
        executed = 0
        for action in self.raw_actions(chunk):
            _, reward, _, _ = self.raw.step(action)
            total += float(reward)
            executed += 1
            self._t += 1
            if self._t >= self.max_episode_steps:
                break
        self._best_chunk = max(self._best_chunk, total / self.act_steps)
        truncated = self._t >= self.max_episode_steps
        info: dict[str, Any] = {"env_steps": executed}
        if truncated:
            info["success"] = self._best_chunk >= SUCCESS_THRESHOLD
        return self._obs(), total, False, truncated, info

    @property
    def simulator_state(self) -> dict[str, Any]:
        return {**robosuite_sim.get_sim_state(self.raw), "t": self._t, "best_chunk": self._best_chunk}

    @simulator_state.setter
    def simulator_state(self, state: dict[str, Any]) -> None:
        robosuite_sim.set_sim_state(self.raw, state)
        self._t = int(state["t"])
        self._best_chunk = float(state["best_chunk"])

    def close(self) -> None:
        self.raw.close()


def make_single_env(
    task: str, normalization: Normalization, act_steps: int, max_episode_steps: int | None, construction_seed: int
) -> RobomimicChunkedEnv:
    return RobomimicChunkedEnv(task, normalization, act_steps, max_episode_steps, construction_seed)


class RobomimicVectorEnv(GymChunkedVectorEnv):
    """``n_envs`` chunked robomimic envs; env ``i`` is built with construction seed ``CONSTRUCTION_SEED + i``."""

    def __init__(
        self,
        task: str,
        n_envs: int,
        seed: int | None = None,
        normalization: Normalization | None = None,
        *,
        act_steps: int = ACT_STEPS,
        max_episode_steps: int | None = None,
        vectorization: Vectorization = "sync",
    ) -> None:
        if normalization is None:
            raise ValueError(f"{task} needs the data set's normalization (obs/action min and max) to build its env")
        robosuite_sim.import_robosuite()  # a missing extra fails here, in one line, not inside a worker
        horizon = max_episode_steps or LAYOUTS[task].horizon
        factories = [
            partial(make_single_env, task, normalization, act_steps, horizon, CONSTRUCTION_SEED + i)
            for i in range(n_envs)
        ]
        super().__init__(
            factories,
            seed,
            normalization,
            act_steps=act_steps,
            max_episode_steps=horizon,
            vectorization=vectorization,
        )
        self.task = task


def make_env(
    task: str,
    n_envs: int,
    seed: int | None = None,
    normalization: Normalization | None = None,
    *,
    vectorization: Vectorization = "sync",
) -> RobomimicVectorEnv:
    return RobomimicVectorEnv(task, n_envs, seed, normalization, vectorization=vectorization)


def robosuite_missing() -> str | None:
    """Why the manipulation tasks cannot run here, or None when robosuite is installed (not imported: cheap)."""
    if importlib.util.find_spec("robosuite") is None:
        return f"robosuite is not installed: {robosuite_sim.INSTALL_HINT}"
    return None


# The reference's robomimic networks; the numbers of updates are chosen so that the pre-trained
# policies leave room for fine-tuning (lift is solved by behaviour cloning within a few thousand
# updates; see the README).
PRETRAIN_512 = RESIDUAL_512_PRETRAIN
PRETRAIN_LIFT = {**PRETRAIN_512, "n_updates": 1_000}
PRETRAIN_CAN = {**PRETRAIN_512, "n_updates": 30_000}
PRETRAIN_SQUARE = {
    **PRETRAIN_512,
    "n_updates": 40_000,
    "mlp_dims": (1024, 1024, 1024),
    "time_dim": 32,
    "cond_mlp_dims": (512, 64),
}


def _spec(task: str, description: str, pretrain: dict[str, Any]) -> TaskSpec:
    layout = LAYOUTS[task]
    return TaskSpec(
        name=task,
        version=1,
        family="robomimic",
        obs_dim=layout.obs_dim,
        act_dim=ACT_DIM,
        act_steps=ACT_STEPS,
        max_episode_steps=layout.horizon,
        make_env=partial(make_env, task),
        gamma=GAMMA,
        has_success=True,
        default_checkpoint=f"{task}-mh-bc",
        dataset=f"robomimic/{task}/mh",
        score_metric="success_rate",
        pretrain=pretrain,
        description=description,
        unavailable=robosuite_missing,
    )


LIFT = _spec("lift", "robomimic Lift on robosuite (obs 19, act 7), success rate, 300 env steps", PRETRAIN_LIFT)
CAN = _spec(
    "can", "robomimic Can (PickPlaceCan) on robosuite (obs 23, act 7), success rate, 300 env steps", PRETRAIN_CAN
)
SQUARE = _spec(
    "square",
    "robomimic Square (NutAssemblySquare) on robosuite (obs 23, act 7), success rate, 400 env steps",
    PRETRAIN_SQUARE,
)
TASKS: dict[str, TaskSpec] = {spec.name: spec for spec in (LIFT, CAN, SQUARE)}
