"""Gymnasium-Robotics for the tasks beyond the study (Fetch, Franka Kitchen, Adroit): quiet import, shared pieces.

gymnasium-robotics is an optional dependency (``pip install 'adpo-bench[robotics]'``); importing
this module does not import it, :func:`import_robotics` does, swallowing the notice it prints.
Each task wraps its Gymnasium env in a subclass of :class:`~adpo_bench.tasks.mujoco.ChunkedActionWrapper`
(normalisation, action chunks, simulator state) and vectorises ``n`` of them with
:class:`RoboticsVectorEnv`.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import sys
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from adpo_bench.extras import MissingExtra, install_hint
from adpo_bench.tasks.base import Normalization
from adpo_bench.tasks.vector import GymChunkedVectorEnv, Vectorization

INSTALL_HINT = install_hint("robotics")


class RoboticsUnavailable(MissingExtra):
    """gymnasium-robotics (the ``robotics`` extra) is not installed or does not import."""


def import_robotics() -> Any:
    """gymnasium_robotics (importing it registers its envs), without the notice it prints."""
    if sys.modules.get("gymnasium_robotics") is not None:
        return sys.modules["gymnasium_robotics"]
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            import gymnasium_robotics
    except ImportError as exc:
        raise RoboticsUnavailable(f"this task needs gymnasium-robotics: {INSTALL_HINT} ({exc})") from None
    return gymnasium_robotics


def robotics_missing() -> str | None:
    """Why the Gymnasium-Robotics tasks cannot run here, or None (checked without importing it)."""
    if importlib.util.find_spec("gymnasium_robotics") is None:
        return f"gymnasium-robotics is not installed: {INSTALL_HINT}"
    return None


def make_robotics_env(env_id: str, max_episode_steps: int, **kwargs: Any) -> gym.Env:
    import_robotics()
    return gym.make(env_id, max_episode_steps=max_episode_steps, disable_env_checker=True, **kwargs)


class SelectObservation(gym.ObservationWrapper):  # type: ignore[misc]
    """A dict observation as one vector: the named entries, concatenated in the order given."""

    def __init__(self, env: gym.Env, keys: Sequence[str]):
        super().__init__(env)
        self.keys = tuple(keys)
        spaces: Any = env.observation_space  # a Dict space
        size = sum(int(np.prod(spaces[key].shape)) for key in self.keys)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (size,), np.float64)

    def observation(self, observation: dict[str, Any]) -> NDArray[np.float64]:
        return np.concatenate([np.asarray(observation[key], dtype=np.float64).ravel() for key in self.keys])


class RoboticsVectorEnv(GymChunkedVectorEnv):
    """``n_envs`` copies of one task's chunked env; env ``i`` is seeded ``seed + i``. A task's ``make_env`` is
    this class with ``task``, ``factory``, ``act_steps`` and ``max_episode_steps`` bound (``functools.partial``)."""

    def __init__(
        self,
        task: str,
        factory: Callable[[Normalization, int], gym.Env],
        n_envs: int,
        seed: int | None = None,
        normalization: Normalization | None = None,
        *,
        act_steps: int,
        max_episode_steps: int,
        vectorization: Vectorization = "sync",
    ):
        if normalization is None:
            raise ValueError(f"{task} needs the data set's normalization (obs/action min and max) to build its env")
        import_robotics()  # a missing extra fails here, in one line, not inside a worker

        def make() -> gym.Env:
            return factory(normalization, act_steps)

        super().__init__(
            [make] * n_envs,
            seed,
            normalization,
            act_steps=act_steps,
            max_episode_steps=max_episode_steps,
            vectorization=vectorization,
        )
        self.task = task
