"""Behaviour policies for the MuJoCo medium data sets: Stable-Baselines3 SAC stopped at "medium".

D4RL made its ``medium`` data by training SAC online, stopping early, and rolling that policy out.
We do the same on the Gymnasium ``-v5`` envs, with these targets (evaluation mean return over
``EVAL_EPISODES`` stochastic episodes; see :data:`MEDIUM_TARGETS`):

* walker2d 3400 and halfcheetah 5000: the returns of behaviour cloning on D4RL's medium-v2 data
  (normalised 75 and 43, the IQL paper's Table 1), so that policies cloned from our data start
  where the study's did;
* hopper 1200, the first target, which its shipped data were made with (D4RL's medium BC: ≈ 1700).

Every task trains from seed 0 but HalfCheetah (:data:`BEHAVIOUR_SEEDS`). A resumed run trains to
the current target.

Training stops at the first evaluation that reaches the target, and that policy is kept; or at
a step cap, and then the best-evaluated snapshot is kept (evaluations are noisy and SAC's return
dips). It is resumable: every ``save_every`` steps the model, its replay buffer and the progress so far are
saved under ``data_root()/behaviour/<task>/``, and a re-run continues from there. A finished
policy (``policy.zip`` + ``policy.json``) is reused as it is; delete the folder to retrain.

Stable-Baselines3 is an optional dependency (``pip install 'adpo-bench[behaviour]'``).
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np

from adpo_bench.datasets.minari_io import data_root, file_sha256
from adpo_bench.extras import MissingExtra, install_hint
from adpo_bench.tasks.mujoco import ENV_IDS

log = logging.getLogger(__name__)

MEDIUM_TARGETS: dict[str, float] = {"hopper": 1200.0, "walker2d": 3400.0, "halfcheetah": 5000.0}
# HalfCheetah's SAC from seed 0 learns to run on its back (rooty ≈ π through the whole episode, return
# ≈ 1,200 at 100k steps), a local optimum it does not leave; seed 1 trains its behaviour policy instead.
BEHAVIOUR_SEEDS: dict[str, int] = {"halfcheetah": 1}
# SAC on one torch thread does about 55-65 env steps/s on the 2-core reference box, so the cap
# allows about five hours per task (resumable across sessions); training stops at the first
# evaluation that reaches the target, which is what decides how long a task takes.
DEFAULT_MAX_STEPS = 1_000_000
EVAL_EVERY = 5_000
EVAL_EPISODES = 5
SAVE_EVERY = 25_000
ALGORITHM = "SAC"
INSTALL_HINT = install_hint("behaviour")

CHECKPOINT = "checkpoint.zip"
REPLAY_BUFFER = "replay_buffer.pkl"
PROGRESS = "progress.json"
POLICY = "policy.zip"
POLICY_INFO = "policy.json"
BEST = "best.zip"
BEST_INFO = "best.json"

Evaluation = tuple[int, float, float]  # (steps trained, mean return, std of the return)


class BehaviourDependencyError(MissingExtra):
    """Stable-Baselines3 is needed to train a behaviour policy and is not installed."""


@dataclass
class BehaviourInfo:
    """Where a behaviour policy's training stands (``finished``) or ended."""

    task: str
    env_id: str
    algorithm: str
    sb3_version: str
    seed: int
    target_return: float
    max_steps: int
    steps_trained: int = 0
    train_wall_s: float = 0.0
    evaluations: list[Evaluation] = field(default_factory=list)
    resumed: int = 0
    finished: bool = False
    policy_eval: Evaluation | None = None  # the evaluation of the policy kept at the finish
    policy_sha256: str | None = None

    @property
    def eval_return(self) -> float | None:
        """The kept policy's evaluation return once finished, else the latest one."""
        if self.policy_eval is not None:
            return self.policy_eval[1]
        return self.evaluations[-1][1] if self.evaluations else None

    @property
    def reached_target(self) -> bool:
        return self.eval_return is not None and self.eval_return >= self.target_return

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["eval_return"] = self.eval_return
        out["reached_target"] = self.reached_target
        return out

    @staticmethod
    def from_dict(data: dict[str, Any]) -> BehaviourInfo:
        fields = {k: v for k, v in data.items() if k not in ("eval_return", "reached_target")}
        fields["evaluations"] = [tuple(e) for e in fields.get("evaluations", [])]
        if fields.get("policy_eval") is not None:
            fields["policy_eval"] = tuple(fields["policy_eval"])
        return BehaviourInfo(**fields)


def require_sb3() -> ModuleType:
    try:
        import stable_baselines3
    except ImportError as exc:
        raise BehaviourDependencyError(
            f"training a behaviour policy needs Stable-Baselines3: `{INSTALL_HINT}` ({exc})"
        ) from exc
    return stable_baselines3


def behaviour_seed(task: str) -> int:
    return BEHAVIOUR_SEEDS.get(task, 0)


def behaviour_dir(task: str, root: str | Path | None = None) -> Path:
    return data_root(root) / "behaviour" / task


def _check_task(task: str) -> str:
    if task not in ENV_IDS:
        raise ValueError(f"no behaviour policy for task {task!r}; known: {sorted(ENV_IDS)}")
    return ENV_IDS[task]


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def _save_atomically(save: Any, path: Path) -> None:
    tmp = path.with_name("tmp-" + path.name)  # keeps the suffix, which SB3 would otherwise add
    save(tmp)
    os.replace(tmp, path)


def read_behaviour_info(task: str, root: str | Path | None = None) -> BehaviourInfo | None:
    """The finished policy's info, or the progress of an unfinished run, or None."""
    folder = behaviour_dir(task, root)
    for name in (POLICY_INFO, PROGRESS):
        if (folder / name).exists():
            return BehaviourInfo.from_dict(json.loads((folder / name).read_text()))
    return None


def load_policy(task: str, root: str | Path | None = None) -> tuple[Any, BehaviourInfo]:
    """The finished behaviour policy (an SB3 ``SAC``) and its info."""
    sb3 = require_sb3()
    folder = behaviour_dir(task, root)
    info = read_behaviour_info(task, root)
    if info is None or not info.finished or not (folder / POLICY).exists():
        raise FileNotFoundError(f"no finished behaviour policy for {task!r} in {folder}; train it first")
    return sb3.SAC.load(folder / POLICY, device="cpu"), info


def evaluate(model: Any, env: gym.Env, episodes: int, seed: int) -> tuple[float, float]:
    """Mean and std of the return over ``episodes`` episodes with stochastic actions."""
    returns = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=False)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns)), float(np.std(returns))


def train_behaviour(
    task: str,
    root: str | Path | None = None,
    *,
    seed: int = 0,
    target: float | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
    eval_every: int = EVAL_EVERY,
    eval_episodes: int = EVAL_EPISODES,
    save_every: int = SAVE_EVERY,
    stop_after: int | None = None,
    torch_threads: int = 1,
    progress: bool = True,
    sac_kwargs: dict[str, Any] | None = None,
) -> BehaviourInfo:
    """Train (or resume, or reuse) the SAC behaviour policy of ``task``.

    ``stop_after`` ends this call after that many new steps, leaving a checkpoint to resume from
    (the policy stays unfinished). ``sac_kwargs`` override SB3's SAC defaults.
    """
    env_id = _check_task(task)
    sb3 = require_sb3()
    import torch

    folder = behaviour_dir(task, root)
    existing = read_behaviour_info(task, root)
    if existing is not None and existing.seed != seed:
        raise ValueError(
            f"{folder} holds the behaviour policy of seed {existing.seed}, not {seed}: "
            f"move it away to train seed {seed}"
        )
    if existing is not None and existing.finished:
        return existing
    folder.mkdir(parents=True, exist_ok=True)

    previous_threads = torch.get_num_threads()
    torch.set_num_threads(torch_threads)
    env = gym.make(env_id)
    eval_env = gym.make(env_id)
    try:
        if existing is not None and (folder / CHECKPOINT).exists() and (folder / REPLAY_BUFFER).exists():
            info = existing
            info.max_steps = max_steps
            info.target_return = MEDIUM_TARGETS[task] if target is None else target
            info.resumed += 1
            model = sb3.SAC.load(folder / CHECKPOINT, env=env, device="cpu")
            model.load_replay_buffer(folder / REPLAY_BUFFER)
            model.set_random_seed(seed + model.num_timesteps)
            log.info("%s: resuming from step %d", task, model.num_timesteps)
        else:
            for stale in (BEST, BEST_INFO):  # left by a run killed before its first checkpoint
                (folder / stale).unlink(missing_ok=True)
            info = BehaviourInfo(
                task=task,
                env_id=env_id,
                algorithm=ALGORITHM,
                sb3_version=sb3.__version__,
                seed=seed,
                target_return=MEDIUM_TARGETS[task] if target is None else target,
                max_steps=max_steps,
            )
            options = {"buffer_size": min(1_000_000, max_steps), **(sac_kwargs or {})}
            model = sb3.SAC("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **options)
        _train_loop(model, info, folder, eval_env, eval_every, eval_episodes, save_every, stop_after, progress)
    finally:
        env.close()
        eval_env.close()
        torch.set_num_threads(previous_threads)
    return info


def _train_loop(
    model: Any,
    info: BehaviourInfo,
    folder: Path,
    eval_env: gym.Env,
    eval_every: int,
    eval_episodes: int,
    save_every: int,
    stop_after: int | None,
    progress: bool,
) -> None:
    from tqdm.auto import tqdm

    start_steps = model.num_timesteps
    last_saved = start_steps
    wall_before = info.train_wall_s
    started = time.monotonic()
    bar = tqdm(total=info.max_steps, initial=start_steps, desc=f"SAC {info.task}", disable=not progress)

    def tick(_locals: dict[str, Any], _globals: dict[str, Any]) -> bool:
        bar.update(1)
        return True

    def checkpoint() -> None:
        info.steps_trained = model.num_timesteps
        info.train_wall_s = wall_before + time.monotonic() - started
        _save_atomically(model.save_replay_buffer, folder / REPLAY_BUFFER)
        _save_atomically(model.save, folder / CHECKPOINT)
        _write_json(folder / PROGRESS, info.to_dict())

    try:
        while model.num_timesteps < info.max_steps and not info.reached_target:
            if stop_after is not None and model.num_timesteps - start_steps >= stop_after:
                checkpoint()
                return
            steps = model.num_timesteps
            chunk = min(eval_every - steps % eval_every, info.max_steps - steps)
            if stop_after is not None:
                chunk = min(chunk, start_steps + stop_after - steps)
            model.learn(chunk, callback=tick, reset_num_timesteps=False, log_interval=1_000_000)
            if model.num_timesteps % eval_every == 0 or model.num_timesteps >= info.max_steps:
                mean, std = evaluate(model, eval_env, eval_episodes, info.seed + 10_000 + model.num_timesteps)
                info.evaluations.append((model.num_timesteps, mean, std))
                _keep_if_best(model, folder, info.evaluations[-1])
                bar.set_postfix(eval_return=f"{mean:.0f}")
                log.info("%s: step %d, eval return %.1f ± %.1f", info.task, model.num_timesteps, mean, std)
            if model.num_timesteps - last_saved >= save_every:
                checkpoint()
                last_saved = model.num_timesteps
    finally:
        bar.close()
    _finish(model, info, folder, wall_before + time.monotonic() - started)


def _best_eval(folder: Path) -> Evaluation | None:
    path = folder / BEST_INFO
    if not path.exists() or not (folder / BEST).exists():
        return None
    steps, mean, std = json.loads(path.read_text())
    return int(steps), float(mean), float(std)


def _keep_if_best(model: Any, folder: Path, evaluation: Evaluation) -> None:
    best = _best_eval(folder)
    if best is None or evaluation[1] > best[1]:
        _save_atomically(model.save, folder / BEST)
        _write_json(folder / BEST_INFO, list(evaluation))


def _finish(model: Any, info: BehaviourInfo, folder: Path, wall_s: float) -> None:
    info.steps_trained = model.num_timesteps
    info.train_wall_s = wall_s
    best = _best_eval(folder)
    if info.reached_target or best is None:
        _save_atomically(model.save, folder / POLICY)
        info.policy_eval = info.evaluations[-1] if info.evaluations else None
    else:
        os.replace(folder / BEST, folder / POLICY)
        info.policy_eval = best
    info.finished = True
    info.policy_sha256 = file_sha256(folder / POLICY)
    _write_json(folder / POLICY_INFO, info.to_dict())
    for name in (CHECKPOINT, REPLAY_BUFFER, PROGRESS, BEST, BEST_INFO):
        (folder / name).unlink(missing_ok=True)
    log.info(
        "%s: finished at step %d, keeping the policy of step %s (eval return %.1f, target %.0f), in %.0f s",
        info.task,
        info.steps_trained,
        info.policy_eval and info.policy_eval[0],
        info.eval_return or float("nan"),
        info.target_return,
        wall_s,
    )
