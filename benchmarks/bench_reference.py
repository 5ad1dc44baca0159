"""The project against the DPPO reference code itself (irom-lab/dppo at 7b10df6), in one run on the
machine at hand: the same Hopper work in both programs, at the same torch thread count, alternating
them (reference, project, reference, project, …), medians and their spread over the repetitions.

    python benchmarks/bench_reference.py --reference DIR [--python PATH] --output reference.md
    python benchmarks/bench_reference.py --reference DIR --scale small      # the machinery, in about a minute

``DIR`` is a checkout of https://github.com/irom-lab/dppo at commit 7b10df6 (without ``--reference``
the benchmark says it skips and exits 0). ``PATH`` is the reference's interpreter, in a virtualenv of
its own (default ``$ADPO_REFERENCE_PYTHON``, else ``/tmp/refenv/bin/python``)::

    python3 -m venv /tmp/refenv
    /tmp/refenv/bin/pip install torch==<the project's> gym==0.22.0 "gymnasium>=1" mujoco "numpy<2" \\
        "hydra-core==1.3.*" "omegaconf==2.3.*" einops tqdm imageio wandb pretty_errors gdown

What runs, per algorithm, each program in a process of its own (both built first, then alternated):

* ``dppo``: DPPO's training iteration at the study's Hopper settings (40 envs × 500 chunk steps × 4,
  batch 5,000, 5 epochs, K = 20 with the last 10 fine-tuned), phase by phase: sampling (the policy's
  denoising chains), env stepping, the rollout in all, the no-grad pass and GAE, the PPO epochs, the
  update in all, the iteration.
* ``dipo``, ``idql``, ``dql``, ``qsm``, ``dawr``: one iteration of each off-policy algorithm at its
  config (the reference's ``ft_<name>_diffusion_mlp.yaml``, AWR's for ``dawr``; the project's `paper`
  suite), its replay buffer full first, at the first iteration in which the actor steps: rollout
  (sampling and env stepping) and update.

The reference's side is benchmarks/reference_agent.py (its agents' own ``run()``, timed from outside
its files); the project's is the `paper` suite's seed-0 AdamW cell built by the harness's CellRunner
(benchmarks/paper_cells.py), ``collect`` then ``update`` as ``CellRunner.run`` runs them. Each
program runs its envs as it does by default (the reference in 40 worker processes, the project in
process). The first ``--warmup`` iterations of each (at least 1: the reference's buffers fill themselves
at their first entry) are not counted. ``--weights`` gives the reference a pre-trained policy and its
normalization (a folder with ``normalization.npz`` and ``pretrain_epoch*_weights.npz``); without it the
reference's networks keep their random initialisation (the weights change an iteration's cost only
through the episodes' lengths).

``--scale small`` (or ``ADPO_BENCH_SCALE=small``): 8 envs × 50 chunk steps, batches of 200, replay
ratio 2, buffers of 250 vector steps, in both programs: it checks the machinery, its times are not the
study's. Run the paper scale only on an otherwise idle machine: under CPU contention torch's
multi-thread mode slows a denoising chain many times over, which measures the contention, not the code.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import IO, Any

HERE = Path(__file__).resolve().parent
DEFAULT_PYTHON = Path(os.environ.get("ADPO_REFERENCE_PYTHON", "/tmp/refenv/bin/python"))
ALGORITHMS = ("dppo", "dipo", "idql", "dql", "qsm", "dawr")
TRANSITION_BUFFERS = ("dipo", "dql")  # buffer_size counts transitions; the others count vector steps
SMALL = {"n_envs": 8, "n_steps": 50, "batch_size": 200, "replay_ratio": 2, "buffer_steps": 250}
PHASES = {
    "sample_s": "sampling",
    "env_s": "env stepping",
    "rollout_s": "rollout",
    "gae_s": "no-grad pass and GAE",
    "epochs_s": "PPO epochs",
    "update_s": "update",
    "iteration_s": "**iteration**",
}

Result = dict[str, float]


def small_buffer(algorithm: str) -> int:
    return SMALL["buffer_steps"] * (SMALL["n_envs"] if algorithm in TRANSITION_BUFFERS else 1)


def reference_overrides(algorithm: str, scale: str) -> list[str]:
    """The reference's Hydra overrides for ``scale`` (none at the paper's)."""
    if scale == "paper":
        return []
    shared = [f"env.n_envs={SMALL['n_envs']}", f"train.n_steps={SMALL['n_steps']}"]
    shared.append(f"train.batch_size={SMALL['batch_size']}")
    if algorithm == "dppo":
        return shared
    return [*shared, f"train.replay_ratio={SMALL['replay_ratio']}", f"train.buffer_size={small_buffer(algorithm)}"]


class Worker:
    """One program's benchmark process: JSON lines out, "go" or "stop" in (benchmarks/reference_agent.py)."""

    def __init__(self, name: str, command: list[str], log: IO[str]) -> None:
        self.name = name
        self.process = subprocess.Popen(
            command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, text=True, cwd=HERE.parent
        )
        self.built: dict[str, Any] = {}
        self.results: list[Result] = []
        self.done = False

    def _receive(self) -> dict[str, Any]:
        assert self.process.stdout is not None
        line = self.process.stdout.readline()
        if not line:
            status = self.process.wait()
            raise RuntimeError(f"the {self.name} worker stopped (exit status {status}); see its log")
        return json.loads(line)  # type: ignore[no-any-return]

    def expect(self, key: str) -> Any:
        message = self._receive()
        if key not in message:
            raise RuntimeError(f"the {self.name} worker sent {message} where {key!r} was due")
        return message[key]

    def start(self) -> None:
        """Wait until the worker is built and waiting before its first iteration."""
        self.built = self.expect("built")
        self.expect("ready")

    def iterate(self) -> Result:
        """One iteration, from a worker waiting before it; when this returns the worker is idle again
        (waiting before the next iteration, or done), so nothing of it runs beside the other program's."""
        self._send("go")
        result: Result = self.expect("result")
        message = self._receive()
        if "ready" not in message and "done" not in message:
            raise RuntimeError(f"the {self.name} worker sent {message} after its iteration")
        self.done = "done" in message
        return result

    def _send(self, command: str) -> None:
        assert self.process.stdin is not None
        self.process.stdin.write(command + "\n")
        self.process.stdin.flush()

    def finish(self) -> None:
        if not self.done:
            raise RuntimeError(f"the {self.name} worker has iterations left")
        self.process.wait()

    def kill(self) -> None:
        """Ask a worker still running to stop (it closes its envs), and kill it if it does not."""
        if self.process.poll() is not None:
            return
        try:
            self._send("stop")
            self.process.wait(timeout=60)
        except (OSError, subprocess.TimeoutExpired):
            self.process.kill()
            self.process.wait()


def reference_command(args: argparse.Namespace, algorithm: str, iterations: int) -> list[str]:
    command = [str(args.python), str(HERE / "reference_agent.py"), "--reference", str(args.reference)]
    command += ["--algorithm", algorithm, "--threads", str(args.threads), "--iterations", str(iterations)]
    if args.weights:
        command += ["--weights", str(args.weights)]
    return [*command, "--override", *reference_overrides(algorithm, args.scale)]


def project_command(args: argparse.Namespace, algorithm: str, iterations: int) -> list[str]:
    command = [sys.executable, str(Path(__file__).resolve()), "--project-worker", algorithm]
    return [*command, "--threads", str(args.threads), "--iterations", str(iterations), "--scale", args.scale]


def measure(args: argparse.Namespace, algorithm: str, logs: Path) -> tuple[Worker, Worker]:
    """Both programs' iterations of ``algorithm``, alternated: (reference, project) with their results."""
    iterations = args.warmup + args.repeats
    with ExitStack() as stack:
        ref_log = stack.enter_context(open(logs / f"{algorithm}-reference.log", "w"))
        own_log = stack.enter_context(open(logs / f"{algorithm}-project.log", "w"))
        workers = (
            Worker("reference", reference_command(args, algorithm, iterations), ref_log),
            Worker("project", project_command(args, algorithm, iterations), own_log),
        )
        try:
            for worker in workers:
                worker.start()
            for i in range(iterations):
                for worker in workers:
                    result = worker.iterate()
                    if i >= args.warmup:
                        worker.results.append(result)
                    print(f"{algorithm} {worker.name} {i}: {result['iteration_s']:.2f} s", flush=True)
            for worker in workers:
                worker.finish()
        finally:
            for worker in workers:
                worker.kill()
    return workers


def seconds(results: list[Result], key: str) -> str:
    values = [r[key] for r in results]
    return f"{statistics.median(values):.2f} ({min(values):.2f}–{max(values):.2f})"


def table(measured: dict[str, tuple[Worker, Worker]]) -> list[str]:
    lines = ["| algorithm | phase | reference s, median (min–max) | project s, median (min–max) | project ÷ reference "]
    lines[0] += "| speed-up |"
    lines.append("| --- | --- | --- | --- | --- | --- |")
    for algorithm, (reference, project) in measured.items():
        for key, label in PHASES.items():
            if key not in reference.results[0] or key not in project.results[0]:
                continue
            ref = statistics.median(r[key] for r in reference.results)
            own = statistics.median(r[key] for r in project.results)
            cells = (seconds(reference.results, key), seconds(project.results, key), f"{own / ref:.2f}")
            lines.append(f"| {algorithm} | {label} | {' | '.join(cells)} | {ref / own:.2f}× |")
    return lines


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return platform.processor() or platform.machine()
    found = re.search(r"^Model name:\s*(.+)$", out, re.MULTILINE)
    return found.group(1).strip() if found else platform.machine()


def math_libraries(config: str) -> str:
    """The BLAS, LAPACK and oneDNN that ``torch.__config__.show()`` names."""
    kept = [line.strip(" -") for line in config.splitlines() if re.search(r"Math Kernel|MKL-DNN|oneDNN|OpenBLAS", line)]
    kept += re.findall(r"(?:BLAS|LAPACK)_INFO=[^,\s]+", config)
    return "; ".join(kept)


def describe(built: dict[str, Any]) -> str:
    return (
        f"torch {built['torch']} (Python {built['python']}), CPU capability {built['capability']}, "
        f"{built['threads']} torch threads, {math_libraries(built['config'])}"
    )


def report(args: argparse.Namespace, measured: dict[str, tuple[Worker, Worker]], started: float, load: str) -> str:
    reference, project = next(iter(measured.values()))
    command = " ".join(["python", "benchmarks/bench_reference.py", *sys.argv[1:]])
    lines = [f"## The project against the reference (irom-lab/dppo 7b10df6), scale {args.scale}", ""]
    lines += table(measured)
    lines += [
        "",
        f"`{command}`: {args.repeats} repetitions after {args.warmup} warm-up, alternating reference and project;",
        f"{time.strftime('%Y-%m-%d %H:%M')}, {time.perf_counter() - started:.0f} s; load average before: {load}, "
        f"after: {load_average()}.",
        f"CPU: {cpu_model()} ({os.cpu_count()} CPUs).",
        f"Reference: {describe(reference.built)}.",
        f"Project: {describe(project.built)}.",
    ]
    return "\n".join(lines) + "\n"


def load_average() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def run(args: argparse.Namespace) -> int:
    if args.reference is None:
        print("bench_reference: no --reference DIR (a checkout of irom-lab/dppo at 7b10df6) given: skipping")
        return 0
    if not args.python.exists():
        print(f"bench_reference: no reference interpreter at {args.python} (--python; see the docstring)")
        return 2
    started, load = time.perf_counter(), load_average()
    measured: dict[str, tuple[Worker, Worker]] = {}
    with tempfile.TemporaryDirectory(prefix="bench-reference-") as scratch:
        logs = args.logs or Path(scratch)
        logs.mkdir(parents=True, exist_ok=True)
        for algorithm in args.only:
            measured[algorithm] = measure(args, algorithm, logs)
    text = report(args, measured, started, load)
    if args.output:
        args.output.write_text(text)
    if args.json:
        raw = {a: {"reference": r.results, "project": p.results} for a, (r, p) in measured.items()}
        args.json.write_text(json.dumps(raw, indent=1) + "\n")
    print(text)
    return 0


# --- the project's side (in a process of its own: ``--project-worker ALGORITHM``) ------------------------


def scaled_cell(algorithm: str, scale: str) -> Any:
    """Seed 0 of the `paper` suite's Hopper AdamW cell, at ``scale`` (small: the reference's small overrides)."""
    from paper_cells import paper_cell

    cell = paper_cell(algorithm, scale="paper")
    if scale == "paper":
        return cell
    config = copy.deepcopy(cell.config)
    config["budget"].update(n_envs=SMALL["n_envs"], n_steps=SMALL["n_steps"], n_eval_envs=SMALL["n_envs"])
    params = config["algorithm"]["params"]
    params["batch_size"] = SMALL["batch_size"]
    if algorithm != "dppo":
        params.update(replay_ratio=SMALL["replay_ratio"], buffer_size=small_buffer(algorithm))
    return dataclasses.replace(cell, config=config)


class Clock:
    """The seconds of each phase of one iteration."""

    def __init__(self) -> None:
        self.seconds: Result = {}
        self.marks: dict[str, float] = {}
        self.in_rollout = False

    def add(self, key: str, seconds: float) -> None:
        self.seconds[key] = self.seconds.get(key, 0.0) + seconds

    def mark(self, key: str) -> None:
        self.marks.setdefault(key, time.perf_counter())

    def wrap(self, owner: object, name: str, key: str | None, mark: str | None = None) -> None:
        """``owner.name`` (on this instance only) timed into ``key`` during the rollout, or marking ``mark``."""
        inner: Callable[..., Any] = getattr(owner, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            if mark is not None:
                self.mark(mark)
            t0 = time.perf_counter()
            out = inner(*args, **kwargs)
            if key is not None and self.in_rollout:
                self.add(key, time.perf_counter() - t0)
            return out

        setattr(owner, name, timed)

    @contextmanager
    def phase(self, key: str) -> Iterator[None]:
        t0 = time.perf_counter()
        yield
        self.seconds[key] = time.perf_counter() - t0


def project_worker(algorithm: str, threads: int, iterations: int, scale: str) -> None:
    import torch
    from paper_cells import cell_runner, fill_buffer
    from reference_agent import Channel

    from adpo_bench.algorithms.replay import ReplayAlgorithm
    from adpo_bench.harness.run_cell import iteration_seed

    channel = Channel()
    cell = scaled_cell(algorithm, scale)
    with tempfile.TemporaryDirectory(prefix="bench-reference-project-") as folder:
        runner = cell_runner(cell, Path(folder), threads=threads)
        torch.set_num_threads(threads)
        algo, envs = runner.algo, runner.train_envs
        clock = Clock()
        clock.wrap(algo, "act", "sample_s")
        for group in envs.groups:
            clock.wrap(group, "step_async", "env_s")
            clock.wrap(group, "step_wait", "env_s")
        if algorithm == "dppo":
            clock.wrap(algo, "_loss", None, mark="first_loss")
        if isinstance(algo, ReplayAlgorithm):
            fill_buffer(algo)
        envs.reset(iteration_seed(cell.seed, 0))
        iteration = algo.config.n_critic_warmup_itr
        channel.send(built=project_description())
        try:
            for _ in range(iterations):
                channel.send(ready=True)
                channel.wait_for_go()
                clock.seconds, clock.marks = {"sample_s": 0.0, "env_s": 0.0}, {}
                clock.in_rollout = True
                with clock.phase("rollout_s"):
                    envs.collect(algo, runner.budget["n_steps"])
                clock.in_rollout = False
                clock.mark("update_start")
                with clock.phase("update_s"):
                    algo.update(iteration)
                channel.send(result=project_result(clock))
        finally:
            runner.close()
    channel.send(done=True)


def project_result(clock: Clock) -> Result:
    result = dict(clock.seconds)
    result["iteration_s"] = result["rollout_s"] + result["update_s"]
    if "first_loss" in clock.marks:
        result["gae_s"] = clock.marks["first_loss"] - clock.marks["update_start"]
        result["epochs_s"] = result["update_s"] - result["gae_s"]
    return result


def project_description() -> dict[str, Any]:
    import torch

    return {
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "capability": torch.backends.cpu.get_cpu_capability(),
        "config": torch.__config__.show(),
        "python": platform.python_version(),
    }


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    from adpo_bench.cpus import allowed_cores

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=Path, help="a checkout of irom-lab/dppo at 7b10df6 (none: skip)")
    parser.add_argument("--python", type=Path, default=DEFAULT_PYTHON, help="the reference's interpreter")
    parser.add_argument("--weights", type=Path, help="the reference's pre-trained policy and normalization")
    default_scale = os.environ.get("ADPO_BENCH_SCALE", "paper")
    parser.add_argument("--scale", choices=["paper", "small"], default=default_scale)
    parser.add_argument("--threads", type=int, default=allowed_cores(), help="torch threads in both programs")
    parser.add_argument("--repeats", type=int, default=3, help="counted iterations of each program")
    parser.add_argument("--warmup", type=int, default=1, help="uncounted iterations of each program (>= 1)")
    parser.add_argument("--only", nargs="+", choices=ALGORITHMS, default=list(ALGORITHMS))
    parser.add_argument("--output", type=Path, help="write the Markdown table here too")
    parser.add_argument("--json", type=Path, help="write every iteration's phases here")
    parser.add_argument("--logs", type=Path, help="keep both programs' logs here")
    parser.add_argument("--project-worker", choices=ALGORITHMS, help=argparse.SUPPRESS)
    parser.add_argument("--iterations", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.warmup < 1:
        # the reference's buffers fill themselves at their first entry, in the first iteration
        parser.error("--repeats must be >= 1 and --warmup >= 1")
    return args


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    args = parse(argv)
    if args.project_worker:
        project_worker(args.project_worker, args.threads, args.iterations, args.scale)
        return 0
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
