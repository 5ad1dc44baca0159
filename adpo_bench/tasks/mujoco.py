"""The Gymnasium MuJoCo locomotion tasks: ``hopper``, ``walker2d``, ``halfcheetah`` (``-v5`` envs).

Each env is wrapped by :class:`ChunkedActionWrapper`, which normalises observations with the data
set's min/max, un-normalises actions, and executes a chunk of ``act_steps`` actions per step
(reward summed over the executed sub-steps, the chunk cut short where the episode ends). The
wrapped envs are vectorised with Gymnasium's ``SyncVectorEnv`` in ``SAME_STEP`` autoreset mode
by default: one MuJoCo step costs less than a pipe round trip, so ``AsyncVectorEnv`` spends more
CPU per env step and on a 2-core box gains nothing (``benchmarks/bench_mujoco_envs.py``).

Besides the ``final_obs`` and ``success`` of the :mod:`adpo_bench.tasks.base` contract, ``info``
carries ``env_steps``: ``(n_envs,)`` the number of env steps each env executed in this chunk.

Scores are normalised with the D4RL reference returns (random and expert policies).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from numpy.typing import NDArray

from adpo_bench.specs import TaskSpec
from adpo_bench.tasks.base import FloatArray, Normalization
from adpo_bench.tasks.vector import GymChunkedVectorEnv, Vectorization, box

ENV_IDS: dict[str, str] = {"hopper": "Hopper-v5", "walker2d": "Walker2d-v5", "halfcheetah": "HalfCheetah-v5"}
DIMS: dict[str, tuple[int, int]] = {"hopper": (11, 3), "walker2d": (17, 6), "halfcheetah": (17, 6)}
D4RL_SCORES: dict[str, tuple[float, float]] = {
    "hopper": (-20.272305, 3234.3),
    "walker2d": (1.629008, 4592.3),
    "halfcheetah": (-280.178953, 12135.0),
}
ACT_STEPS = 4
EPISODE_STEPS = 1000

INTEGRATION_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


class ChunkedActionWrapper(gym.Wrapper):  # type: ignore[misc]
    """One env seen through the data set's normalisation, stepped one action chunk at a time.

    Subclasses for tasks with a success notion override :meth:`start_episode`, :meth:`track` (called
    with each env step's info) and :meth:`episode_success`; tasks whose env keeps state outside
    MuJoCo's integration state (a goal, counters, model fields) override :meth:`extra_state` and
    :meth:`restore_extra_state` (called before the physics is restored, so model fields set there take
    effect), and set ``keeps_stale_kinematics`` when the env reads body or site positions between
    steps: ``mj_step`` leaves them as computed before its integration, and a restored env must
    see those values, not the fresh ones ``mj_forward`` would compute.
    """

    keeps_stale_kinematics = False

    def __init__(self, env: gym.Env, normalization: Normalization, act_steps: int):
        super().__init__(env)
        env_actions = box(env.action_space)
        obs_dim, act_dim = box(env.observation_space).shape[0], env_actions.shape[0]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (act_steps, act_dim), np.float32)
        self.normalization = normalization
        self._low = env_actions.low.astype(np.float64)
        self._high = env_actions.high.astype(np.float64)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[FloatArray, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.start_episode()
        return self.normalization.normalize_obs(obs), info

    def raw_actions(self, chunk: NDArray[Any]) -> NDArray[np.float64]:
        """The env-space actions a normalised chunk stands for."""
        actions = self.normalization.unnormalize_action(np.clip(np.asarray(chunk, dtype=np.float64), -1.0, 1.0))
        return np.clip(actions, self._low, self._high)  # type: ignore[no-any-return]

    def start_episode(self) -> None:
        """A new episode begins (after the env's reset)."""

    def track(self, info: dict[str, Any]) -> None:
        """One env step happened; ``info`` is the env's own."""

    def episode_success(self, info: dict[str, Any]) -> bool | None:
        """Whether the episode that just ended (``info``: its last step's) succeeded; None: no success notion."""
        return None

    def extra_state(self) -> dict[str, Any]:
        return {}

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        del state

    @property
    def simulator_state(self) -> dict[str, Any]:
        """The simulator's full integration state, the time-limit counter, the reset RNG and the task's extra state."""
        base: Any = self.env.unwrapped  # a MuJoCo env: .model and .data
        state = {
            "physics": physics_state(base.model, base.data),
            "elapsed_steps": int(self.env.get_wrapper_attr("_elapsed_steps")),
            "rng": base.np_random.bit_generator.state,
            **self.extra_state(),
        }
        if self.keeps_stale_kinematics:
            state["kinematics"] = {name: np.array(getattr(base.data, name)) for name in KINEMATICS}
        return state

    @simulator_state.setter
    def simulator_state(self, state: dict[str, Any]) -> None:
        base: Any = self.env.unwrapped
        self.restore_extra_state(state)  # model fields first: mj_forward below sees them
        restore_physics(base.model, base.data, state["physics"])
        for name, values in state.get("kinematics", {}).items():
            getattr(base.data, name)[...] = values
        self.env.set_wrapper_attr("_elapsed_steps", int(state["elapsed_steps"]))
        base.np_random.bit_generator.state = state["rng"]

    def step(self, chunk: NDArray[Any]) -> tuple[FloatArray, float, bool, bool, dict]:
        total = 0.0
        executed = 0
        env_info: dict[str, Any] = {}
        for action in self.raw_actions(chunk):
            obs, reward, terminated, truncated, env_info = self.env.step(action)
            self.track(env_info)
            total += float(reward)
            executed += 1
            if terminated or truncated:
                break
        info: dict[str, Any] = {"env_steps": executed}
        if terminated or truncated:
            success = self.episode_success(env_info)
            if success is not None:
                info["success"] = success
        return self.normalization.normalize_obs(obs), total, bool(terminated), bool(truncated), info


# What mj_kinematics, mj_comPos and mj_comVel compute from the state (positions, frames, velocities).
KINEMATICS = (
    "xpos",
    "xquat",
    "xmat",
    "xipos",
    "ximat",
    "geom_xpos",
    "geom_xmat",
    "site_xpos",
    "site_xmat",
    "subtree_com",
    "cinert",
    "cdof",
    "cvel",
)


def physics_state(model: Any, data: Any) -> NDArray[np.float64]:
    physics = np.empty(mujoco.mj_stateSize(model, INTEGRATION_STATE))
    mujoco.mj_getState(model, data, physics, INTEGRATION_STATE)
    return physics


def restore_physics(model: Any, data: Any, physics: NDArray[Any]) -> None:
    mujoco.mj_setState(model, data, np.asarray(physics, dtype=np.float64), INTEGRATION_STATE)
    mujoco.mj_forward(model, data)


def make_single_env(
    env_id: str, normalization: Normalization, act_steps: int = ACT_STEPS, max_episode_steps: int = EPISODE_STEPS
) -> ChunkedActionWrapper:
    return ChunkedActionWrapper(gym.make(env_id, max_episode_steps=max_episode_steps), normalization, act_steps)


class MujocoVectorEnv(GymChunkedVectorEnv):
    """``n_envs`` chunked, normalised copies of a Gymnasium MuJoCo env; env ``i`` is seeded ``seed + i``."""

    def __init__(
        self,
        env_id: str,
        n_envs: int,
        seed: int | None = None,
        normalization: Normalization | None = None,
        *,
        act_steps: int = ACT_STEPS,
        max_episode_steps: int = EPISODE_STEPS,
        vectorization: Vectorization = "sync",
    ):
        if normalization is None:
            raise ValueError(
                f"{env_id} needs the data set's normalization (obs/action min and max) to build its env; "
                "pass the Normalization saved with the checkpoint or computed from the data set"
            )
        factory = partial(make_single_env, env_id, normalization, act_steps, max_episode_steps)
        super().__init__(
            [factory] * n_envs,
            seed,
            normalization,
            act_steps=act_steps,
            max_episode_steps=max_episode_steps,
            vectorization=vectorization,
        )
        self.env_id = env_id


def make_env(
    env_id: str,
    n_envs: int,
    seed: int | None = None,
    normalization: Normalization | None = None,
    *,
    vectorization: Vectorization = "sync",
) -> MujocoVectorEnv:
    return MujocoVectorEnv(env_id, n_envs, seed, normalization, vectorization=vectorization)


def _spec(name: str, description: str) -> TaskSpec:
    obs_dim, act_dim = DIMS[name]
    score_min, score_max = D4RL_SCORES[name]
    return TaskSpec(
        name=name,
        version=1,
        family="gym",
        obs_dim=obs_dim,
        act_dim=act_dim,
        act_steps=ACT_STEPS,
        max_episode_steps=EPISODE_STEPS,
        make_env=partial(make_env, ENV_IDS[name]),
        gamma=0.99,
        score_min=score_min,
        score_max=score_max,
        has_success=False,
        default_checkpoint=f"{name}-medium-bc",
        dataset=f"adpo_bench/{name}/medium-v0",
        pretrain={"mlp_dims": (512, 512, 512), "time_dim": 16, "activation": "relu", "n_updates": 50_000},
        description=description,
        reference_time_limit_terminal=True,  # D4RL registers the v2 envs with gym 0.22's TimeLimit(1000)
    )


HOPPER = _spec("hopper", "Gymnasium Hopper-v5 (obs 11, act 3), chunks of 4, scored against D4RL's references")
WALKER2D = _spec("walker2d", "Gymnasium Walker2d-v5 (obs 17, act 6), chunks of 4, scored against D4RL's references")
HALFCHEETAH = _spec(
    "halfcheetah", "Gymnasium HalfCheetah-v5 (obs 17, act 6), chunks of 4, scored against D4RL's references"
)
TASKS: dict[str, TaskSpec] = {spec.name: spec for spec in (HOPPER, WALKER2D, HALFCHEETAH)}
