"""Every benchmark of the project in one run, and one table of their figures.

    python benchmarks/run_all.py --output /tmp/bench            # all of it, at the study's scale
    python benchmarks/run_all.py --output /tmp/bench --only optimizers update
    python benchmarks/run_all.py --output /tmp/bench --reference DIR     # and the reference itself (part ``reference``)
    ADPO_BENCH_SCALE=small python benchmarks/run_all.py --output /tmp/bench-check   # a quick check of the machinery

Each part runs in its own process and leaves its raw results in ``--output`` (pytest-benchmark JSON,
result stores, the scripts' JSON); the table, ``benchmarks.md`` there, puts every comparison the
README quotes side by side as ratios measured in the same run (each part's table, with its command, time and
load average, is kept in ``--output``/parts, so that parts run at different times make one report):

* ``iteration`` (a): the paper-scale DPPO iteration on Hopper (benchmarks/suites/paper-dppo-iteration.toml,
  medians of 3 iterations per arm), its rollout and update, against the reference code's 58.7 s; and
  the same with the envs in two groups stepping in worker processes while the policy samples the
  other group (``env_groups = 2``, ``env_workers = 1``).
* ``rollout`` (b): the harness's rollout against the env alone and the sampler alone (bench_rollout.py).
* ``update`` (c): DPPO's update phases against a bare loop of the same network work, at 1 and 2 threads,
  and the sampler at 1 and 2 threads (bench_update.py).
* ``optimizers`` (d): ADAPG's step against fused and foreach AdamW (bench_optimizers.py).
* ``algorithms`` (e): one paper-scale iteration of each algorithm, the optimizer step's share (bench_algorithms.py).
* ``evaluations`` (e): one paper-scale evaluation of each cell, its pre-trained policy (bench_algorithms.py).
* ``memory`` (f): peak resident memory of a DPPO and a DQL cell (10⁶-transition buffer), and its growth over
  3 iterations (memory.py).
* ``executors`` (g): smoke cells per hour with 2 local workers (fork server, fresh interpreters) against 1
  (executor_overhead.py).
* ``reference``, only with ``--reference DIR`` (a checkout of irom-lab/dppo at 7b10df6): DPPO's iteration
  phase by phase and one iteration of each off-policy algorithm, the project against the reference code
  itself, alternated in one run at the same thread count (bench_reference.py; ``--reference-python``: its
  interpreter).
* ``cost``: the `paper` suite's locomotion cells priced at (e)'s iterations and evaluations, per cell and in
  total, on this machine and (an estimate from (b)'s env rate and the assumptions named in ``cost``) on a GPU node.

``ADPO_BENCH_SCALE=small`` shrinks (c), (e), (f) and ``reference`` (benchmarks/paper_cells.py);
``ADPO_BENCH_DEVICE=cuda`` runs (c), (e) and (f) on a GPU.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from adpo_bench import registry
from adpo_bench.cpus import allowed_cores
from adpo_bench.harness.plan import plan
from adpo_bench.harness.run_cell import evaluation_schedule
from adpo_bench.harness.suite import load_suite

HERE = Path(__file__).resolve().parent
LOCOMOTION = ("hopper", "walker2d", "halfcheetah")
REFERENCE_ITERATION_S = 58.7  # the DPPO reference code on a 2-core box (README, "Performance")
PYTEST = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", "-o", "addopts=", "--benchmark-only"]

Table = list[str]


def row(*cells: object) -> str:
    return "| " + " | ".join(str(cell) for cell in cells) + " |"


def header(*names: str) -> Table:
    return [row(*names), row(*["---"] * len(names))]


def run(command: list[str], log: Path) -> None:
    print("$", " ".join(command), flush=True)
    with open(log, "w") as out:
        result = subprocess.run(command, stdout=out, stderr=subprocess.STDOUT, check=False, cwd=HERE.parent)
    if result.returncode != 0:
        raise RuntimeError(f"{command[2:4]} failed with exit status {result.returncode}; see {log}")


def pytest_benchmark(
    name: str, output: Path, file: str | None = None, select: str | None = None
) -> list[dict[str, Any]]:
    """benchmarks/bench_{file or name}.py's benchmarks (those ``-k select`` picks), in ``output``/{name}.json."""
    target = output / f"{name}.json"
    command = [*PYTEST, str(HERE / f"bench_{file or name}.py"), f"--benchmark-json={target}"]
    run([*command, *(["-k", select] if select else [])], output / f"{name}.log")
    return json.loads(target.read_text())["benchmarks"]  # type: ignore[no-any-return]


def by_name(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    return {row["name"]: row for row in rows}


def seconds(row: dict[str, Any], stat: str = "median") -> float:
    return float(row["stats"][stat])


def overlapped(suite: Path, output: Path) -> Path:
    """The suite with its 40 envs in two groups stepping in worker processes while the policy samples."""
    text = suite.read_text().replace('name = "paper-dppo-iteration"', 'name = "paper-dppo-iteration-overlap"')
    text = text.replace("[budget]\n", "[budget]\nenv_groups = 2\n").replace(
        "[execution]\n", "[execution]\nenv_workers = 1\n"
    )
    target = output / "paper-dppo-iteration-overlap.toml"
    target.write_text(text)
    return target


def iteration(output: Path) -> Table:
    results = output / "paper-iter"
    plain = HERE / "suites" / "paper-dppo-iteration.toml"
    table = header("envs", "arm", "rollout s", "update s", "iteration s", "× the reference's 58.7 s")
    for layout, suite in (("one group, in process", plain), ("two groups in workers", overlapped(plain, output))):
        command = [sys.executable, "-m", "adpo_bench", "run", "--all", "--suite", str(suite), "--results", str(results)]
        # every core, as the reference's 2 threads: the harness's default would leave out the cores
        # the previous part's load average still counts as busy
        command += ["--threads", str(allowed_cores()), "--quiet"]
        run([*command, "--leaderboards", str(output / "paper-iter-leaderboard")], output / "iteration.log")
        for log in sorted((results / suite.stem).rglob("iterations.jsonl")):
            rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
            rollout = statistics.median(r["rollout_s"] for r in rows)
            update = statistics.median(r["update_s"] for r in rows)
            total = rollout + update
            speedup = REFERENCE_ITERATION_S / total
            numbers = (f"{rollout:.1f}", f"{update:.1f}", f"**{total:.1f}**", f"{speedup:.2f}× faster")
            table.append(row(layout, log.parent.parent.name, *numbers))
    return table


def rollout(output: Path) -> Table:
    rows = by_name(pytest_benchmark("rollout", output))
    loop = seconds(rows["test_rollout[in-process]"])
    table = header("layout", "s per rollout", "env steps/s", "× the in-process loop")
    for layout in ("env-only", "sampler-only", "in-process", "2-workers"):
        s = seconds(rows[f"test_rollout[{layout}]"])
        rate = rows[f"test_rollout[{layout}]"]["extra_info"].get("env_steps_per_s", "")
        table.append(row(layout, f"{s:.3f}", rate, f"{loop / s:.2f}"))
    env, sampler = seconds(rows["test_rollout[env-only]"]), seconds(rows["test_rollout[sampler-only]"])
    table.append(row("env + sampler (sum)", f"{env + sampler:.3f}", "", f"{loop / (env + sampler):.2f}"))
    return table


def update(output: Path) -> Table:
    rows = by_name(pytest_benchmark("update", output))
    columns = (
        "threads",
        "phase",
        "DPPO s",
        "bare loop s",
        "bare ÷ DPPO (target ≥ 0.80)",
        "DPPO GFLOP/s",
        "bare, bf16 s",
    )
    table = header(*columns)
    for threads in (1, 2):
        prepare, full = (
            {work: rows[f"test_update[{phase}-{work}-{threads}]"] for work in ("dppo", "bare", "bare-bf16")}
            for phase in ("update-prepare", "update-full")
        )
        phases = {"before the minibatches": (prepare, 0.0), "whole update": (full, 0.0)}
        phases["minibatches (whole − before)"] = (full, 1.0)
        for phase, (measured, minus_prepare) in phases.items():
            dppo, bare, bf16 = (
                seconds(measured[work]) - minus_prepare * seconds(prepare[work])
                for work in ("dppo", "bare", "bare-bf16")
            )
            gflop = measured["dppo"]["extra_info"]["gflop"] - minus_prepare * prepare["dppo"]["extra_info"]["gflop"]
            numbers = (f"{dppo:.2f}", f"{bare:.2f}", f"{bare / dppo:.2f}", f"{gflop / dppo:.0f}", f"{bf16:.2f}")
            table.append(row(threads, phase, *numbers))
    for dtype in ("float32", "bfloat16"):
        for threads in (1, 2):
            matmul = rows[f"test_matmul[{dtype}-{threads}]"]
            rate = matmul["extra_info"]["gflop"] / seconds(matmul, "min")
            what = f"a bare 50,000×512 by 512×512 matmul in {dtype} (the ceiling)"
            table.append(row(threads, what, "", "", "", f"{rate:.0f}", ""))
    one, two = seconds(rows["test_sampler[1]"]), seconds(rows["test_sampler[2]"])
    sampler = f"{one * 1e3:.1f} / {two * 1e3:.1f}"
    table.append(row("1 / 2", "sampler, one rollout step (ms)", sampler, "", f"2 threads: {one / two:.2f}×", "", ""))
    return table


def optimizers(output: Path) -> Table:
    rows = pytest_benchmark("optimizers", output)
    table = header("network", "optimizer", "ms per step (min)", "× fused AdamW")
    for group in sorted({r["group"] for r in rows}):
        members = {r["params"]["name"]: r for r in rows if r["group"] == group}
        base = seconds(members["adamw-fused"], "min")
        for name, member in members.items():
            ms = seconds(member, "min")
            table.append(row(member["params"]["network"], name, f"{ms * 1e3:.2f}", f"{ms / base:.2f}"))
    return table


def algorithms(output: Path) -> Table:
    rows = pytest_benchmark("algorithms", output, select="test_iteration")
    table = header("cell", "rollout s", "update s", "iteration s", "grad steps", "optimizer step s", "its share")
    for result in rows:
        info = result["extra_info"]
        total = info["rollout_s"] + info["update_s"]
        step = info["optimizer_step_s"]
        numbers = (f"{info['rollout_s']:.1f}", f"{info['update_s']:.1f}", f"{total:.1f}", info["grad_steps"])
        table.append(row(result["name"].removeprefix("test_"), *numbers, f"{step:.2f}", f"{step / total:.1%}"))
    return table


def evaluations(output: Path) -> Table:
    rows = pytest_benchmark("evaluations", output, file="algorithms", select="test_evaluation")
    table = header("cell", "evaluation s", "episodes", "mean episode length")
    for result in rows:
        info = result["extra_info"]
        numbers = (f"{seconds(result):.1f}", info["episodes"], f"{info['episode_length_mean']:.0f}")
        table.append(row(result["name"].removeprefix("test_"), *numbers))
    return table


def memory(output: Path) -> Table:
    target = output / "memory.json"
    # DQL holds a 10^6-transition buffer; DIPO's is as large, its iterations slower
    command = [sys.executable, str(HERE / "memory.py"), "--cells", "dppo", "dql", "--iterations", "3"]
    run([*command, "--output", str(target)], output / "memory.log")
    table = header(
        "cell", "replay buffer MiB", "peak RSS MiB", "RSS after the first / last iteration MiB", "growth MiB"
    )
    for cell in json.loads(target.read_text()):
        rss = f"{cell['rss_first_mib']:.0f} / {cell['rss_last_mib']:.0f}"
        growth = f"{cell['growth_mib']:+.1f} (over {len(cell['iterations'])} iterations)"
        table.append(row(cell["cell"], f"{cell['buffer_mib']:.0f}", f"{cell['peak_mib']:.0f}", rss, growth))
    return table


def executors(output: Path) -> Table:
    folder = output / "executors"
    script = str(HERE / "executor_overhead.py")
    run([sys.executable, script, "--output", str(folder), "--skip-start-cost"], output / "executors.log")
    result = json.loads((folder / "overhead.json").read_text())
    table = header("local workers", "cells run", "smoke cells", "wall s", "cells per hour", "÷ 1 worker")
    one = result["throughput"][0]["cells_per_hour"]
    for r in result["throughput"]:
        numbers = (r["cells"], f"{r['wall_s']:.0f}", f"{r['cells_per_hour']:.0f}", f"{r['cells_per_hour'] / one:.2f}×")
        table.append(row(r["workers"], r["processes"], *numbers))
    return table


# The GPU node of the cost model, an estimate (no GPU measured it): the network work of an iteration runs
# GPU_NETWORK_SPEEDUP times faster than on one core here, and its env steps run at (b)'s env-alone rate on
# each of GPU_NODE_ENV_CORES cores (the harness's env workers, `env_groups` of them).
GPU_NETWORK_SPEEDUP = 100.0
GPU_NODE_ENV_CORES = 8


def cost(output: Path) -> Table:
    """The `paper` suite's locomotion cells at (e)'s measured Hopper iteration and evaluation times:
    per cell its training iterations and evaluations, in total the sum over its cells (one torch thread
    each, so a 2-core box runs two at a time). With (b)'s env-alone rate it also splits each iteration
    into env stepping and the rest (network work) and estimates the cell on a GPU node."""
    iterations, evaluated = by_cell(output, "algorithms"), by_cell(output, "evaluations")
    measured = {cell: {**info, "eval_s": evaluated[cell]["seconds"]} for cell, info in iterations.items()}
    env_rate = env_alone_rate(output)
    cells = [c for c in plan(load_suite("paper")) if c.task in LOCOMOTION]
    columns = ["cell", "iteration s", "evaluation s", "iterations + evaluations", "h per cell", "cells", "CPU-h"]
    table = header(*columns, *(["GPU node: h per cell (estimate)"] if env_rate else []))
    total_h = total_gpu_h = 0.0
    total_cells = 0
    for (algorithm, arm), info in sorted(measured.items()):
        mine = [c for c in cells if c.algorithm == algorithm and c.arm == arm]
        budget = mine[0].config["budget"]
        n_iterations = budget["n_iterations"]
        n_evaluations = len(evaluation_schedule(n_iterations, budget["eval_every"])) + 1
        per_iteration = info["rollout_s"] + info["update_s"]
        hours = (n_iterations * per_iteration + n_evaluations * info["eval_s"]) / 3600
        total_h += hours * len(mine)
        total_cells += len(mine)
        counts = f"{n_iterations} + {n_evaluations}"
        numbers = [f"{per_iteration:.1f}", f"{info['eval_s']:.1f}", counts, f"{hours:.1f}", str(len(mine))]
        numbers.append(f"{hours * len(mine):.0f}")
        if env_rate:
            act_steps = registry.tasks.get(mine[0].task).act_steps
            env_s = budget["n_envs"] * budget["n_steps"] * act_steps / env_rate
            network_s = max(per_iteration - env_s, 0.0)
            gpu_iteration = env_s / GPU_NODE_ENV_CORES + network_s / GPU_NETWORK_SPEEDUP
            gpu_h = (n_iterations * gpu_iteration + n_evaluations * info["eval_s"] / GPU_NODE_ENV_CORES) / 3600
            total_gpu_h += gpu_h * len(mine)
            numbers.append(f"{gpu_h:.1f}")
        table.append(row(f"{algorithm}-{arm}", *numbers))
    days = total_h / 2 / 24
    total = ["locomotion, all", "", "", "", "", str(total_cells), f"**{total_h:.0f}** ({days:.0f} days, 2 at a time)"]
    if env_rate:
        total.append(f"**{total_gpu_h:.0f}** GPU-node-h")
    table.append(row(*total))
    return table


def by_cell(output: Path, part: str) -> dict[tuple[str, str], dict[str, Any]]:
    """A bench_algorithms part's results in ``output`` by (algorithm, arm): extra_info and the round's seconds."""
    source = output / f"{part}.json"
    if not source.exists():
        raise RuntimeError(f"the cost model needs (e)'s results, {source}: run the `{part}` part first")
    return {
        (r["params"]["algorithm"], r["params"]["arm"]): {**r["extra_info"], "seconds": seconds(r)}
        for r in json.loads(source.read_text())["benchmarks"]
    }


def env_alone_rate(output: Path) -> float | None:
    """(b)'s env steps per second of the env alone on one core, if (b) ran into ``output``."""
    source = output / "rollout.json"
    if not source.exists():
        return None
    rows = by_name(json.loads(source.read_text())["benchmarks"])
    return float(rows["test_rollout[env-only]"]["extra_info"]["env_steps_per_s"])


PARTS: dict[str, tuple[str, Callable[[Path], Table]]] = {
    "iteration": ("(a) A paper-scale DPPO iteration on Hopper", iteration),
    "rollout": ("(b) The rollout against the env alone and the sampler alone (20 envs × 50 chunk steps)", rollout),
    "update": ("(c) DPPO's update against a bare loop of the same work, 1 and 2 threads", update),
    "optimizers": ("(d) One optimizer step, ADAPG against AdamW (one thread)", optimizers),
    "algorithms": ("(e) One paper-scale iteration of each algorithm", algorithms),
    "evaluations": ("(e) One paper-scale evaluation of each cell's pre-trained policy", evaluations),
    "memory": ("(f) Resident memory", memory),
    "executors": ("(g) Cells per hour with 2 local workers against 1 (smoke)", executors),
    "cost": ("The `paper` suite's locomotion cells priced at (e)'s Hopper times (one thread per cell)", cost),
}


REFERENCE_TITLE = "The project against the reference code itself (irom-lab/dppo 7b10df6), alternated in one run"


def reference(output: Path, source: Path, python: Path) -> Table:
    """bench_reference.py against the reference checkout ``source``: its table and the machine it ran on."""
    target = output / "reference.md"
    command = [sys.executable, str(HERE / "bench_reference.py"), "--reference", str(source), "--python", str(python)]
    command += ["--output", str(target), "--json", str(output / "reference.json")]
    run([*command, "--logs", str(output / "reference-logs")], output / "reference.log")
    return target.read_text().splitlines()[2:]


def selected_parts(args: argparse.Namespace) -> dict[str, tuple[str, Callable[[Path], Table]]]:
    """The parts to run: ``--only``'s, else all; ``reference`` only when ``--reference`` is given."""
    parts = dict(PARTS)
    if args.reference is not None:
        part = functools.partial(reference, source=args.reference, python=args.reference_python)
        parts["reference"] = (REFERENCE_TITLE, part)
    keys = args.only or list(parts)
    missing = [key for key in keys if key not in parts]
    if missing:
        raise SystemExit(f"run_all: the part {missing[0]!r} needs --reference DIR")
    return {key: parts[key] for key in keys}


def load_average() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", type=Path, required=True, help="a folder for the raw results and benchmarks.md")
    parser.add_argument("--only", nargs="+", choices=[*PARTS, "reference"], help="only these parts")
    parser.add_argument("--reference", type=Path, help="a checkout of irom-lab/dppo at 7b10df6: runs `reference`")
    parser.add_argument(
        "--reference-python", type=Path, default=Path(os.environ.get("ADPO_REFERENCE_PYTHON", "/tmp/refenv/bin/python"))
    )
    args = parser.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    parts = args.output / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    scale = os.environ.get("ADPO_BENCH_SCALE", "paper")
    device = os.environ.get("ADPO_BENCH_DEVICE", "cpu")
    command = " ".join(["python", "benchmarks/run_all.py", *sys.argv[1:]])
    for key, (title, part) in selected_parts(args).items():
        started, load_before = time.perf_counter(), load_average()
        table = part(args.output)
        context = (
            f"`{command}` (scale {scale}, device {device}) on {platform.machine()} with {os.cpu_count()} CPUs, "
            f"{time.strftime('%Y-%m-%d %H:%M')}, {time.perf_counter() - started:.0f} s; "
            f"load average before: {load_before}, after: {load_average()}."
        )
        (parts / f"{key}.md").write_text("\n".join([f"## {title}", "", *table, "", context]) + "\n")
        write_report(args.output)
    print((args.output / "benchmarks.md").read_text())


def write_report(output: Path) -> None:
    """benchmarks.md: the latest table of every part that has run into ``output``, in the parts' order."""
    tables = [output / "parts" / f"{key}.md" for key in [*PARTS, "reference"]]
    lines = ["# adpo_bench benchmarks", ""]
    lines += [line for table in tables if table.exists() for line in (table.read_text(), "")]
    (output / "benchmarks.md").write_text("\n".join(lines))


if __name__ == "__main__":
    main()
