"""Frozen descriptions of the things the registries hold: tasks and pre-trained checkpoints.

A spec is plain data plus, for tasks, the factory that builds its vectorised environment.
``describe()`` gives the JSON-able part that is recorded with every result.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class TaskSpec:
    """A fine-tuning task: a vectorised, chunked, normalised environment and how to score it.

    ``make_env(n_envs, seed)`` returns a :class:`adpo_bench.tasks.base.ChunkedVectorEnv` whose
    observations and actions are normalised to [-1, 1] and whose step executes a chunk of
    ``act_steps`` actions per env.
    """

    name: str
    version: int
    family: str
    obs_dim: int
    act_dim: int
    act_steps: int
    max_episode_steps: int
    make_env: Callable[..., Any]
    gamma: float = 0.99
    score_min: float | None = None
    score_max: float | None = None
    has_success: bool = False
    default_checkpoint: str | None = None
    dataset: str | None = None
    normalize_from_data: bool = True
    score_metric: str = "normalized_score"
    pretrain: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    unavailable: Callable[[], str | None] | None = None
    # Whether the reference's env stack reports a time limit as terminal: gym 0.22's TimeLimit under its
    # MultiStep wrapper says terminated = truncated = True there (robomimic's: terminated = False).
    # Not part of describe(): it changes nothing unless a budget's reference_time_limits is set.
    reference_time_limit_terminal: bool = False

    def missing(self) -> str | None:
        """Why this task cannot run here (an optional dependency is missing), or None when it can."""
        return None if self.unavailable is None else self.unavailable()

    def normalized_score(self, episode_return: float) -> float | None:
        """(return − min) / (max − min), the D4RL convention (0 = reference min, 1 = reference max)."""
        if self.score_min is None or self.score_max is None:
            return None
        return (episode_return - self.score_min) / (self.score_max - self.score_min)

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "version": self.version,
            "family": self.family,
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "act_steps": self.act_steps,
            "max_episode_steps": self.max_episode_steps,
            "gamma": self.gamma,
            "score_min": self.score_min,
            "score_max": self.score_max,
            "has_success": self.has_success,
            "score_metric": self.score_metric,
        }


@dataclass(frozen=True)
class CheckpointSpec:
    """A pre-trained diffusion policy file, pinned by its sha256, with its provenance."""

    name: str
    task: str
    path: Path
    sha256: str
    dataset: str
    rebuild: str
    extra: dict[str, Any] = field(default_factory=dict)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "task": self.task, "sha256": self.sha256, "dataset": self.dataset}
