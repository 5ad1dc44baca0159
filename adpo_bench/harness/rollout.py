"""Rollouts and evaluations over groups of vectorised environments.

The ``n_envs`` envs of a cell are split into groups, each a task env of its own, run in this
process or in a worker process. The loop is staggered: while one group's envs step (in their
worker), the policy samples the next chunk for another group, so env stepping and policy
sampling overlap. With one in-process group it degenerates to the plain synchronous loop.
Grouping fixes which envs share a policy batch but not their seeds: env i of the cell is
always seeded with ``seed + i``.
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch
from numpy.typing import NDArray

from adpo_bench.algorithms.base import Transition
from adpo_bench.tasks.base import Normalization


class Actor(Protocol):
    def act(self, obs: torch.Tensor, *, deterministic: bool) -> tuple[torch.Tensor, dict[str, torch.Tensor]]: ...


class Learner(Actor, Protocol):
    def observe(self, transition: Transition) -> None: ...


StepResult = tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]


class InProcessGroup:
    def __init__(self, make_env: Callable[..., Any], n_envs: int, normalization: Normalization) -> None:
        self.env = make_env(n_envs, None, normalization)
        self.n_envs = n_envs

    def reset(self, seed: int) -> NDArray[np.float32]:
        return self.env.reset(seed=seed)[0]  # type: ignore[no-any-return]

    def step_async(self, actions: NDArray[np.float32]) -> None:
        self.env.step_async(actions)

    def step_wait(self) -> StepResult:
        return self.env.step_wait()  # type: ignore[no-any-return]

    def get_state(self) -> dict[str, Any]:
        return self.env.get_state()  # type: ignore[no-any-return]

    def set_state(self, state: dict[str, Any]) -> None:
        self.env.set_state(state)

    def close(self) -> None:
        self.env.close()


def _worker(conn: Any, make_env: Callable[..., Any], n_envs: int, normalization: Normalization) -> None:
    env = None
    try:
        env = make_env(n_envs, None, normalization)
        while True:
            command, data = conn.recv()
            if command == "reset":
                conn.send(("ok", env.reset(seed=data)[0]))
            elif command == "step":
                conn.send(("ok", env.step(data)))
            elif command == "get_state":
                conn.send(("ok", env.get_state()))
            elif command == "set_state":
                env.set_state(data)
                conn.send(("ok", None))
            elif command == "close":
                break
    except Exception:
        conn.send(("error", traceback.format_exc()))
    finally:
        if env is not None:
            env.close()
        conn.close()


class WorkerGroup:
    """A group of envs stepped in a worker process (started with forkserver)."""

    def __init__(self, make_env: Callable[..., Any], n_envs: int, normalization: Normalization) -> None:
        ctx = mp.get_context("forkserver")
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(target=_worker, args=(child, make_env, n_envs, normalization), daemon=True)
        self._process.start()
        child.close()
        self.n_envs = n_envs

    def _receive(self) -> Any:
        status, payload = self._conn.recv()
        if status == "error":
            raise RuntimeError(f"env worker failed:\n{payload}")
        return payload

    def reset(self, seed: int) -> NDArray[np.float32]:
        self._conn.send(("reset", seed))
        return self._receive()  # type: ignore[no-any-return]

    def step_async(self, actions: NDArray[np.float32]) -> None:
        self._conn.send(("step", actions))

    def step_wait(self) -> StepResult:
        return self._receive()  # type: ignore[no-any-return]

    def get_state(self) -> dict[str, Any]:
        self._conn.send(("get_state", None))
        return self._receive()  # type: ignore[no-any-return]

    def set_state(self, state: dict[str, Any]) -> None:
        self._conn.send(("set_state", state))
        self._receive()

    def close(self) -> None:
        if self._process.is_alive():
            try:
                self._conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
            self._process.join(timeout=5)
        if self._process.is_alive():
            self._process.kill()


def time_limit_as_terminal(
    terminated: NDArray[np.bool_], truncated: NDArray[np.bool_]
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Gymnasium's (terminated, truncated) as gym 0.22's ``TimeLimit`` under the reference's ``MultiStep``
    reports them: the limit ends the episode as terminal and is a truncation only where the env did not
    terminate in that step too (Gymnasium says truncated there as well)."""
    return terminated | truncated, truncated & ~terminated


@dataclass
class EpisodeStats:
    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)  # in env steps
    successes: list[bool] = field(default_factory=list)


class EnvPool:
    """``n_envs`` envs in ``n_groups`` groups, in-process or in ``workers`` worker processes."""

    def __init__(
        self,
        make_env: Callable[..., Any],
        n_envs: int,
        normalization: Normalization,
        *,
        n_groups: int = 1,
        workers: bool = False,
        device: torch.device | None = None,
        time_limits_terminal: bool = False,
        act_on_final_obs: bool = False,
    ) -> None:
        if n_envs % n_groups:
            raise ValueError(f"n_envs {n_envs} is not divisible by n_groups {n_groups}")
        per_group = n_envs // n_groups
        group_cls = WorkerGroup if workers else InProcessGroup
        self.groups = [group_cls(make_env, per_group, normalization) for _ in range(n_groups)]
        self.n_envs = n_envs
        self.per_group = per_group
        self.device = device or torch.device("cpu")
        self.time_limits_terminal = time_limits_terminal
        self.act_on_final_obs = act_on_final_obs
        self._obs: list[NDArray[np.float32]] | None = None
        self._running_return = np.zeros(n_envs)
        self._running_length = np.zeros(n_envs, dtype=np.int64)

    def close(self) -> None:
        for group in self.groups:
            group.close()

    def _reset(self, seed: int) -> list[NDArray[np.float32]]:
        return [g.reset(seed + i * self.per_group) for i, g in enumerate(self.groups)]

    def reset(self, seed: int) -> None:
        """Start fresh episodes in every env; ``collect`` continues from wherever the envs are."""
        self._obs = self._reset(seed)
        self._running_return[:] = 0.0
        self._running_length[:] = 0

    def state(self) -> dict[str, Any] | None:
        """Everything needed to continue the current episodes exactly, or None if the task cannot save it."""
        if self._obs is None:
            return None
        try:
            envs = [g.get_state() for g in self.groups]
        except NotImplementedError:
            return None
        return {
            "envs": envs,
            "obs": list(self._obs),
            "running_return": self._running_return.copy(),
            "running_length": self._running_length.copy(),
        }

    def load_state(self, state: dict[str, Any]) -> None:
        self._reset(0)  # a reset first: wrappers refuse to step an env that was never reset
        for group, env_state in zip(self.groups, state["envs"], strict=True):
            group.set_state(env_state)
        self._obs = [np.asarray(o, dtype=np.float32) for o in state["obs"]]
        self._running_return[:] = state["running_return"]
        self._running_length[:] = state["running_length"]

    def _act(self, algo: Actor, obs: NDArray[np.float32], deterministic: bool) -> tuple[Any, ...]:
        obs_t = torch.from_numpy(obs).to(self.device)
        actions, extras = algo.act(obs_t, deterministic=deterministic)
        return obs_t, actions, extras

    def collect(self, algo: Learner, n_steps: int) -> EpisodeStats:
        """Run ``n_steps`` vector steps from the envs' current state, handing each to ``algo.observe``."""
        if self._obs is None:
            raise RuntimeError("reset the pool before collecting")
        stats = EpisodeStats()
        running, length = self._running_return, self._running_length
        pending = []
        for group, obs in zip(self.groups, self._obs, strict=True):
            pending.append(self._act(algo, obs, deterministic=False))
            group.step_async(pending[-1][1].cpu().numpy())
        for step in range(n_steps):
            parts = []
            for g, group in enumerate(self.groups):
                result = group.step_wait()
                parts.append((pending[g], result))
                self._obs[g] = self._next_input(result)
                if step + 1 < n_steps:
                    pending[g] = self._act(algo, self._obs[g], deterministic=False)
                    group.step_async(pending[g][1].cpu().numpy())
            transition, reward, done, success = self._merge(parts)
            algo.observe(transition)
            running += reward
            length += np.concatenate([r[4]["env_steps"] for _, r in parts])
            for i in np.flatnonzero(done):
                stats.returns.append(float(running[i]))
                stats.lengths.append(int(length[i]))
                stats.successes.append(bool(success[i]))
            running[done] = 0.0
            length[done] = 0
        return stats

    def _next_input(self, result: StepResult) -> NDArray[np.float32]:
        """What the policy acts on next: the envs' observations, or with ``act_on_final_obs`` the final
        observation of each episode truncated in this step (not terminated: the reference's stacks never
        report both), as the reference's IDQL and QSM pass it on through a shallow copy of the vector env's
        observation dict into which they wrote the final observations for their replay buffer."""
        obs, _, terminated, truncated, info = result
        if not self.act_on_final_obs:
            return obs
        ended = (truncated & ~terminated)[:, None]
        return np.where(ended, info["final_obs"], obs).astype(np.float32)

    def _merge(
        self, parts: list[tuple[Any, StepResult]]
    ) -> tuple[Transition, NDArray[Any], NDArray[Any], NDArray[Any]]:
        reward = np.concatenate([r[1] for _, r in parts])
        terminated = np.concatenate([r[2] for _, r in parts])
        truncated = np.concatenate([r[3] for _, r in parts])
        if self.time_limits_terminal:
            terminated, truncated = time_limit_as_terminal(terminated, truncated)
        final_obs = np.concatenate([r[4]["final_obs"] for _, r in parts])
        success = np.concatenate([r[4]["success"] for _, r in parts])
        extras_keys = parts[0][0][2].keys()
        dev = self.device
        transition = Transition(
            obs=torch.cat([p[0] for p, _ in parts]),
            actions=torch.cat([p[1] for p, _ in parts]),
            reward=torch.from_numpy(reward).to(dev),
            terminated=torch.from_numpy(terminated).to(dev),
            truncated=torch.from_numpy(truncated).to(dev),
            next_obs=torch.from_numpy(final_obs).to(dev),
            extras={k: torch.cat([p[2][k] for p, _ in parts]) for k in extras_keys},
            continuation_obs=torch.from_numpy(np.concatenate([r[0] for _, r in parts])).to(dev),
        )
        return transition, reward, terminated | truncated, success

    def evaluate(self, algo: Actor, seed: int, max_steps: int) -> EpisodeStats:
        """One full episode per env with deterministic sampling, from a reset with ``seed``."""
        stats = EpisodeStats()
        returns = np.zeros(self.n_envs)
        lengths = np.zeros(self.n_envs, dtype=np.int64)
        finished = np.zeros(self.n_envs, dtype=bool)
        success = np.zeros(self.n_envs, dtype=bool)
        obs_groups = self._reset(seed)
        for _ in range(max_steps):
            for group, obs in zip(self.groups, obs_groups, strict=True):
                group.step_async(self._act(algo, obs, deterministic=True)[1].cpu().numpy())
            results = [group.step_wait() for group in self.groups]
            obs_groups = [r[0] for r in results]
            reward = np.concatenate([r[1] for r in results])
            done = np.concatenate([r[2] | r[3] for r in results])
            ended_success = np.concatenate([r[4]["success"] for r in results])
            env_steps = np.concatenate([r[4]["env_steps"] for r in results])
            active = ~finished
            returns[active] += reward[active]
            lengths[active] += env_steps[active]
            newly = active & done
            success[newly] = ended_success[newly]
            finished |= done
            if finished.all():
                break
        if not finished.all():
            raise RuntimeError(f"evaluation did not finish every episode within {max_steps} steps")
        stats.returns = returns.tolist()
        stats.lengths = lengths.tolist()
        stats.successes = success.tolist()
        return stats
