"""One Hopper fine-tuning agent of the DPPO reference code (irom-lab/dppo at 7b10df6), timed phase by
phase from outside its files, for benchmarks/bench_reference.py.

It runs in the reference's own interpreter (never the project's: it imports nothing of adpo_bench):

    PYTHON benchmarks/reference_agent.py --reference DIR --algorithm dppo --threads 2 --iterations 4

It composes the reference's config ``cfg/gym/finetune/hopper-v2/ft_<algorithm>_diffusion_mlp.yaml``
with Hydra, builds the agent class the config names and calls its own ``run()``. Timers wrap, on the
agent's instances only, the model's ``forward`` (sampling), the vector env's ``step`` (env stepping),
the model's ``loss`` (DPPO: its first call ends the no-grad pass and GAE) and the actor's LR
scheduler's ``step``, which each agent calls right after its update (the iteration's end). Replay
buffers (the deques that ``run()`` makes) start full of random entries shaped like the first one
appended, and ``run()`` starts at ``train.n_critic_warmup_itr``, the first iteration in which the actor
steps. ``hopper-medium-v2`` is registered as gymnasium's Hopper-v5 behind the gym-0.22 API (d4rl
itself would download data sets), with a normalization and pre-trained weights from ``--weights``
(a folder with ``normalization.npz`` and ``pretrain_epoch*_weights.npz``) or, without it, a made-up
normalization and the networks' random initialisation.

The parent talks through file descriptors: one JSON line per message on the original stdout
(``{"ready": ...}`` before each iteration, ``{"result": ...}`` after it), "go" or "stop" on stdin
before each iteration; the reference's own printing goes to stderr.
"""

from __future__ import annotations

import argparse
import collections
import importlib
import json
import math
import os
import sys
import tempfile
import time
import types
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

CONFIGS = {name: f"ft_{name}_diffusion_mlp" for name in ("ppo", "dipo", "idql", "dql", "qsm", "awr")}
ALGORITHMS = {"dppo": "ppo", "dipo": "dipo", "idql": "idql", "dql": "dql", "qsm": "qsm", "dawr": "awr"}
OBS_DIM, ACT_DIM = 11, 3


class Channel:
    """JSON lines to the parent on the process's original stdout; commands from stdin."""

    def __init__(self) -> None:
        self._out = os.fdopen(os.dup(1), "w", buffering=1)
        os.dup2(2, 1)  # the reference's prints go to stderr from here on

    def send(self, **message: Any) -> None:
        self._out.write(json.dumps(message) + "\n")

    def wait_for_go(self) -> None:
        command = sys.stdin.readline().strip()
        if command != "go":
            raise SystemExit(0)


class Phases:
    """Seconds of each phase of the iteration under way; ``send`` reports and clears them."""

    def __init__(self, channel: Channel, n_steps: int) -> None:
        self.channel, self.n_steps = channel, n_steps
        self.awaiting_start = True
        self.in_rollout = False
        self.env_steps = 0
        self.seconds: dict[str, float] = {}
        self.marks: dict[str, float] = {}

    def add(self, key: str, seconds: float) -> None:
        self.seconds[key] = self.seconds.get(key, 0.0) + seconds

    def mark(self, key: str) -> None:
        self.marks.setdefault(key, time.perf_counter())

    def start(self) -> None:
        self.channel.send(ready=True)
        self.channel.wait_for_go()
        self.awaiting_start, self.in_rollout, self.env_steps = False, True, 0
        self.seconds, self.marks = {"sample_s": 0.0, "env_s": 0.0}, {}
        self.mark("start")

    def end(self) -> None:
        if self.awaiting_start:
            return
        self.mark("end")
        m = self.marks
        result = {**self.seconds, "rollout_s": m["rollout_end"] - m["start"], "update_s": m["end"] - m["rollout_end"]}
        if "first_loss" in m:
            result.update(gae_s=m["first_loss"] - m["rollout_end"], epochs_s=m["end"] - m["first_loss"])
        result["iteration_s"] = m["end"] - m["start"]
        self.channel.send(result=result)
        self.awaiting_start = True


def timed(fn: Callable[..., Any], after: Callable[[float], None], before: Callable[[], None] | None = None) -> Any:
    """``fn`` with ``before()`` ahead of each call and ``after(seconds)`` once it returns."""

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if before is not None:
            before()
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        after(time.perf_counter() - t0)
        return out

    return wrapper


def hook(agent: Any, phases: Phases, split_update: bool) -> None:
    """Timers on the agent's own instances (the reference's files stay as they are); ``split_update``:
    DPPO's, whose first ``loss`` ends its no-grad pass and GAE."""

    def before_sample() -> None:
        if phases.awaiting_start:
            phases.start()

    def after_sample(seconds: float) -> None:
        if phases.in_rollout:
            phases.add("sample_s", seconds)

    def after_env(seconds: float) -> None:
        phases.add("env_s", seconds)
        phases.env_steps += 1
        if phases.env_steps == phases.n_steps:
            phases.in_rollout = False
            phases.mark("rollout_end")

    agent.model.forward = timed(agent.model.forward, after_sample, before_sample)
    agent.venv.step = timed(agent.venv.step, after_env)
    if split_update:
        agent.model.loss = timed(agent.model.loss, lambda _: None, lambda: phases.mark("first_loss"))
    agent.actor_lr_scheduler.step = timed(agent.actor_lr_scheduler.step, lambda _: phases.end())


class FullDeque(collections.deque):  # type: ignore[type-arg]
    """A bounded deque made empty that fills itself to ``maxlen`` with random entries shaped like the
    first one appended: the replay buffer of an agent whose run is well under way."""

    def __init__(self, iterable: Iterable[Any] = (), maxlen: int | None = None) -> None:
        super().__init__(iterable, maxlen)
        self._fill = maxlen is not None and len(self) == 0

    def _fill_like(self, entry: Any) -> None:
        self._fill = False
        assert self.maxlen is not None
        n = self.maxlen
        rng = np.random.default_rng(0)
        if isinstance(entry, np.ndarray) and entry.dtype == np.bool_:
            super().extend(np.zeros((n, *entry.shape), dtype=np.bool_))
        elif isinstance(entry, np.ndarray):
            super().extend(rng.uniform(-1.0, 1.0, size=(n, *entry.shape)).astype(entry.dtype))
        elif isinstance(entry, bool | np.bool_):
            super().extend([False] * n)
        else:
            super().extend(rng.standard_normal(n).tolist())

    def append(self, entry: Any) -> None:
        if self._fill:
            self._fill_like(entry)
        super().append(entry)

    def extend(self, entries: Iterable[Any]) -> None:
        entries = list(entries)
        if self._fill and entries:
            self._fill_like(entries[0])
        super().extend(entries)


def register_hopper() -> None:
    """``d4rl.gym_mujoco`` as the reference imports it: ``hopper-medium-v2`` in gym 0.22's registry."""
    gym = importlib.import_module("gym")
    registration = importlib.import_module("gym.envs.registration")
    hopper_v5: Any = importlib.import_module("gymnasium.envs.mujoco.hopper_v5")
    base: Any = hopper_v5.HopperEnv

    class OldApiHopper(base):  # type: ignore[misc]
        """gymnasium's Hopper-v5 with gym 0.22's reset and step and its Box spaces."""

        def __init__(self, render: bool = False, **kwargs: Any) -> None:
            super().__init__(**kwargs)
            for name in ("action_space", "observation_space"):
                box = getattr(self, name)
                setattr(self, name, gym.spaces.Box(low=box.low, high=box.high, shape=box.shape, dtype=box.dtype))

        def reset(self, **kwargs: Any) -> Any:
            return super().reset()[0]

        def step(self, action: Any) -> tuple[Any, float, bool, dict[str, Any]]:
            obs, reward, terminated, _, _ = super().step(action)
            return obs, reward, terminated, {}

        def seed(self, seed: int | None = None) -> list[int | None]:
            return [seed]

    stand_in = types.ModuleType("d4rl")
    stand_in.gym_mujoco = types.ModuleType("d4rl.gym_mujoco")  # type: ignore[attr-defined]
    sys.modules.update({"d4rl": stand_in, "d4rl.gym_mujoco": stand_in.gym_mujoco})  # type: ignore[attr-defined]
    registration.register(id="hopper-medium-v2", entry_point=OldApiHopper, max_episode_steps=1000)


def fixtures(folder: Path, weights: Path | None) -> tuple[Path, Path | None]:
    """The normalization file and the pre-trained checkpoint (None: random initialisation)."""
    torch = importlib.import_module("torch")
    folder.mkdir(parents=True, exist_ok=True)
    normalization = folder / "normalization.npz"
    if weights is None:
        obs, act = np.full(OBS_DIM, 10.0), np.ones(ACT_DIM)
        np.savez(normalization, obs_min=-obs, obs_max=obs, action_min=-act, action_max=act)
        return normalization, None
    normalization.write_bytes((weights / "normalization.npz").read_bytes())
    (arrays,) = sorted(weights.glob("pretrain_epoch*_weights.npz"))
    stored = np.load(arrays)
    ema = {k.removeprefix("ema/"): torch.from_numpy(stored[k]) for k in stored.files if k.startswith("ema/")}
    checkpoint = folder / "state.pt"
    torch.save({"ema": ema}, checkpoint)
    return normalization, checkpoint


def overrides(args: argparse.Namespace, normalization: Path, checkpoint: Path | None, logdir: Path) -> list[str]:
    values = [
        "device=cpu",
        "wandb=null",
        f"logdir={logdir}",
        f"normalization_path={normalization}",
        f"base_policy_path={checkpoint if checkpoint else 'null'}",
        f"train.n_train_itr={args.iterations}",
    ]
    if checkpoint is None:
        values.append("model.network_path=null")
    return values + list(args.override)


def build(args: argparse.Namespace, work: Path) -> Any:
    sys.path.insert(0, str(args.reference))
    os.environ.setdefault("D4RL_SUPPRESS_IMPORT_ERROR", "1")
    hydra = importlib.import_module("hydra")
    omegaconf = importlib.import_module("omegaconf")
    for name, resolver in (("eval", eval), ("round_up", math.ceil), ("round_down", math.floor)):
        omegaconf.OmegaConf.register_new_resolver(name, resolver, replace=True)
    register_hopper()
    normalization, checkpoint = fixtures(work / "fixtures", args.weights)
    for variable in ("DPPO_LOG_DIR", "DPPO_DATA_DIR"):
        os.environ.setdefault(variable, str(work))
    config_dir = args.reference / "cfg" / "gym" / "finetune" / "hopper-v2"
    with hydra.initialize_config_dir(config_dir=str(config_dir), version_base=None):
        cfg = hydra.compose(
            config_name=CONFIGS[ALGORITHMS[args.algorithm]],
            overrides=overrides(args, normalization, checkpoint, work / "log"),
        )
    omegaconf.OmegaConf.resolve(cfg)
    agent_module, _, agent_class = cfg["_target_"].rpartition(".")
    module: Any = importlib.import_module(agent_module)
    module.deque = FullDeque  # the deques run() makes for its buffers
    torch = importlib.import_module("torch")
    torch.set_num_threads(args.threads)
    agent = getattr(module, agent_class)(cfg)
    torch.set_num_threads(args.threads)
    return agent, cfg


def start_at_actor_steps(agent: Any, cfg: Any, iterations: int) -> None:
    """Train from ``n_critic_warmup_itr`` on, every envs reset once before the first iteration."""
    first = int(cfg.train.get("n_critic_warmup_itr", 0))
    agent.itr, agent.n_train_itr, agent.force_train = first, first + iterations, True
    keep = agent.reset_at_iteration
    agent.reset_at_iteration = True
    reset = agent.reset_env_all

    def reset_once(*a: Any, **kw: Any) -> Any:
        agent.reset_at_iteration = keep
        return reset(*a, **kw)

    agent.reset_env_all = reset_once


def describe() -> dict[str, Any]:
    torch = importlib.import_module("torch")
    return {
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "capability": torch.backends.cpu.get_cpu_capability(),
        "config": torch.__config__.show(),
        "python": sys.version.split()[0],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=Path, required=True, help="the reference's checkout")
    parser.add_argument("--algorithm", choices=list(ALGORITHMS), required=True)
    parser.add_argument("--threads", type=int, required=True)
    parser.add_argument("--iterations", type=int, required=True, help="iterations to run (warm-up included)")
    parser.add_argument("--weights", type=Path, help="a folder with normalization.npz and pretrain_epoch*_weights.npz")
    parser.add_argument("--override", nargs="*", default=[], help="Hydra overrides (the benchmark's scale)")
    args = parser.parse_args()
    channel = Channel()
    with tempfile.TemporaryDirectory(prefix="dppo-reference-") as scratch:
        agent, cfg = build(args, Path(scratch))
        start_at_actor_steps(agent, cfg, args.iterations)
        hook(agent, Phases(channel, int(cfg.train.n_steps)), split_update=args.algorithm == "dppo")
        channel.send(built=describe())
        try:
            agent.run()
        finally:
            agent.venv.close()
    channel.send(done=True)


if __name__ == "__main__":
    main()
