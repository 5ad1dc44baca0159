"""The robomimic tasks' demonstrations, made here: ``adpo-bench data make lift-mh`` (and ``can-mh``, ``square-mh``).

robomimic's multi-human ("mh") data sets cannot be downloaded here, so the scripted experts of
:mod:`adpo_bench.datasets.manipulation_experts` stand in for its operators: each attempt is one
episode of the task from a seeded reset, driven by the expert with a per-episode style. As in
robomimic, only successful attempts become demonstrations, and a demonstration ends soon after
the task first succeeds (the expert keeps holding for a few more steps, drawn per attempt, so
the data also shows what to do once the object is up or placed). Attempts are numbered; attempt
``k`` draws its env seed and expert generator from ``(seed, k)``, and its env is built with the
construction seed of its block of ``BLOCK`` attempts (Lift draws its cube's size at
construction), so the data set is a function of its seed.

Demonstrations are written in chunks (:class:`~adpo_bench.datasets.robomimic_io.ChunkedWriter`)
that survive a kill; making again continues after the last finished chunk.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from adpo_bench.datasets import robomimic_io
from adpo_bench.datasets.manipulation_experts import EXPERTS, episode_rngs, make_expert
from adpo_bench.datasets.robomimic_io import ChunkedWriter, Demonstration, stack_observations
from adpo_bench.tasks import robosuite_sim

DATASET_NAME = "mh"
SEED = 2024
N_DEMOS = 200
CHUNK = 10
BLOCK = 10
HOLD_STEPS = (5, 25)
MAX_FAILED_FRACTION = 0.7


@dataclass(frozen=True)
class Attempt:
    demonstration: Demonstration | None  # None when the attempt did not succeed
    steps: int


def attempt(task: str, env: Any, index: int, seed: int) -> Attempt:
    """Attempt ``index``: a seeded reset, then the expert until it has held success for a while or time is up."""
    layout = robosuite_sim.LAYOUTS[task]
    env_seed, rng = episode_rngs(seed, index)
    robosuite_sim.seed_env(env, env_seed)
    env.reset()
    expert = make_expert(task, rng)
    expert.reset(env)
    hold = int(rng.integers(HOLD_STEPS[0], HOLD_STEPS[1] + 1))
    observations = [robosuite_sim.named_observations(env, layout)]
    actions, rewards, states = [], [], []
    first_success: int | None = None
    for step in range(layout.horizon):
        states.append(np.array(env.sim.get_state().flatten()))
        action = expert.act(env)
        _, reward, _, _ = env.step(action)
        actions.append(action)
        rewards.append(float(reward))
        observations.append(robosuite_sim.named_observations(env, layout))
        if reward >= 1.0 and first_success is None:
            first_success = step
        if first_success is not None and step - first_success + 1 >= hold:
            break
    if first_success is None:
        return Attempt(None, len(actions))
    demo = Demonstration(
        observations=stack_observations(observations),
        actions=np.asarray(actions, dtype=np.float64),
        rewards=np.asarray(rewards, dtype=np.float64),
        states=np.asarray(states, dtype=np.float64),
    )
    return Attempt(demo, len(actions))


def make_demonstrations(
    task: str,
    root: str | None = None,
    *,
    n_demos: int = N_DEMOS,
    seed: int = SEED,
    name: str = DATASET_NAME,
    progress: bool = True,
    force: bool = False,
) -> dict[str, Any]:
    """Make (or finish making) the data set ``robomimic/<task>/<name>``; returns its manifest."""
    source = robomimic_io.dataset_id(task, name)
    writer = ChunkedWriter(
        robomimic_io.dataset_path(source, root),
        task=task,
        env_version=robosuite_sim.robosuite_version(),
        env_kwargs=robosuite_sim.env_kwargs(task),
    )
    if force:
        writer.discard()
    done = writer.episodes_done
    state = writer.last_progress() or {"next_attempt": 0, "attempts": 0, "failed": 0, "steps": 0}
    bar = tqdm(total=n_demos, initial=done, desc=f"{task} demonstrations", unit="demo", disable=not progress)
    env, block = None, -1
    pending: list[Demonstration] = []
    index = int(state["next_attempt"])
    try:
        while done + len(pending) < n_demos:
            if index // BLOCK != block:
                if env is not None:
                    env.close()
                block = index // BLOCK
                env = robosuite_sim.make_raw_env(task, seed=seed * 1000 + block)
            result = attempt(task, env, index, seed)
            index += 1
            state["attempts"] += 1
            state["steps"] += result.steps
            if result.demonstration is None:
                state["failed"] += 1
                if state["attempts"] >= 20 and state["failed"] > MAX_FAILED_FRACTION * state["attempts"]:
                    raise RuntimeError(f"the {task} expert fails {state['failed']} of {state['attempts']} attempts")
            else:
                pending.append(result.demonstration)
                bar.update(1)
            if len(pending) == CHUNK or (pending and done + len(pending) == n_demos):
                writer.add(pending, {**state, "next_attempt": index})
                done += len(pending)
                pending = []
    finally:
        bar.close()
        if env is not None:
            env.close()
    final = writer.last_progress() or state
    provenance = {
        "maker": f"{task}-{name}",
        "command": f"adpo-bench data make {task}-{name}",
        "expert": f"{EXPERTS[task].__module__}.{EXPERTS[task].__name__}",
        "seed": seed,
        "n_demos": n_demos,
        "attempts": final["attempts"],
        "failed_attempts": final["failed"],
        "expert_success_rate": (final["attempts"] - final["failed"]) / max(final["attempts"], 1),
        "robosuite": robosuite_sim.robosuite_version(),
    }
    writer.finish(provenance)
    return robomimic_io.write_manifest(source, provenance=provenance, root=root)
