"""Peak resident memory of `paper` suite cells on Hopper, DPPO and replay-based ones with their buffer
full, and whether it grows over iterations.

Each cell (seed 0 of the suite's Hopper cell for the algorithm, in ``--arm``) runs in a fresh
process, this script re-run with ``--child``, built by the harness's CellRunner as a cell is (its
train and eval envs in the process, as the suite's ``env_workers = 0`` has them). A replay
algorithm's buffer is then filled to capacity by ``observe`` calls of random vector steps of the
buffer's shapes. Its tensors are allocated at full size (and zeroed, so resident) when it is built;
the fill makes the updates run as on a full buffer (DAWR's copies the whole filled part, in time
order, every time). Then ``--iterations`` training iterations as ``CellRunner.run`` makes them,
``collect`` then ``update``, numbered from the algorithm's ``n_critic_warmup_itr`` so that the actor
steps in every one; after each, the process's current RSS (VmRSS in /proc/self/status) and its peak
so far (``ru_maxrss``, or VmHWM where that is higher). "RSS before" is the RSS once built and filled,
before the first iteration; growth is the RSS after the last iteration minus after the first. No
evaluations and no checkpoints run.

    python benchmarks/memory.py --scale paper --iterations 5 --output /tmp/memory.json
    python benchmarks/memory.py --scale small --iterations 3   # a check's size (benchmarks/paper_cells.py)

``--cells`` picks the algorithms (default: dppo, idql and dql, whose buffers hold 10⁶ transitions).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import torch
from paper_cells import SCALE, cell_runner, fill_buffer, paper_cell

from adpo_bench.algorithms.replay import ReplayAlgorithm
from adpo_bench.harness.run_cell import iteration_seed
from adpo_bench.harness.suite import load_suite

TASK = "hopper"
MIB = 1024 * 1024


def memory_mib() -> tuple[float, float]:
    """(current RSS, peak RSS) of this process. The peak is the larger of VmHWM and ru_maxrss (KiB on
    Linux): the kernel updates its high-water mark lazily, so ru_maxrss alone can lag VmRSS read after it."""
    fields = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines() if ":" in line)
    rss, hwm = (int(fields[key].split()[0]) for key in ("VmRSS", "VmHWM"))
    return rss * 1024 / MIB, max(hwm, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024 / MIB


def measure(algorithm: str, arm: str, scale: str, iterations: int) -> dict[str, Any]:
    """Build and run one cell in this process; its memory after each step of the way."""
    cell = paper_cell(algorithm, TASK, arm, scale)
    with tempfile.TemporaryDirectory() as folder:
        runner = cell_runner(cell, Path(folder))
        torch.set_num_threads(runner.threads)
        algo = runner.algo
        buffer_bytes = 0
        try:
            if isinstance(algo, ReplayAlgorithm):
                fill_buffer(algo)
                buffer_bytes = sum(t.numel() * t.element_size() for t in algo.buffer.data.values())
            before, _ = memory_mib()
            runner.train_envs.reset(iteration_seed(cell.seed, 0))
            start = algo.config.n_critic_warmup_itr
            rows = []
            for iteration in range(start, start + iterations):
                runner.train_envs.collect(algo, runner.budget["n_steps"])
                algo.update(iteration)
                rss, peak = memory_mib()
                rows.append({"iteration": iteration, "rss_mib": rss, "peak_mib": peak})
        finally:
            runner.close()
    return {
        "cell": f"{algorithm}+{arm} on {TASK} ({scale})",
        "n_envs": runner.budget["n_envs"],
        "n_steps": runner.budget["n_steps"],
        "torch_threads": runner.threads,
        "buffer_mib": buffer_bytes / MIB,
        "rss_before_mib": before,
        "rss_first_mib": rows[0]["rss_mib"],
        "rss_last_mib": rows[-1]["rss_mib"],
        "growth_mib": rows[-1]["rss_mib"] - rows[0]["rss_mib"],
        "peak_mib": rows[-1]["peak_mib"],
        "iterations": rows,
    }


def run_child(algorithm: str, arm: str, scale: str, iterations: int) -> dict[str, Any]:
    command = [sys.executable, __file__, "--child", algorithm, "--arm", arm, "--scale", scale]
    done = subprocess.run([*command, "--iterations", str(iterations)], stdout=subprocess.PIPE, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def table(results: list[dict[str, Any]]) -> str:
    lines = [
        "| cell | buffer MiB | RSS before MiB | RSS after first MiB | RSS after last MiB | growth MiB | peak RSS MiB |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        numbers = (r[k] for k in ("buffer_mib", "rss_before_mib", "rss_first_mib", "rss_last_mib", "growth_mib"))
        lines.append(f"| {r['cell']} | " + " | ".join(f"{x:.1f}" for x in numbers) + f" | {r['peak_mib']:.1f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scale", choices=["paper", "small"], default=SCALE, help="default: $ADPO_BENCH_SCALE, else paper"
    )
    parser.add_argument("--iterations", type=int, default=5)
    parser.add_argument("--cells", nargs="+", default=["dppo", "idql", "dql"], metavar="ALGORITHM")
    parser.add_argument("--arm", default="adamw")
    parser.add_argument("--output", type=Path, help="also write the results, per iteration, as JSON")
    parser.add_argument("--child", metavar="ALGORITHM", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.iterations < 1:
        parser.error("--iterations must be at least 1")
    if args.child:
        print(json.dumps(measure(args.child, args.arm, args.scale, args.iterations)))
        return
    suite = load_suite("paper")
    for name, known in ((args.arm, suite.arms), *((a, suite.algorithms) for a in args.cells)):
        if name not in known:
            parser.error(f"{name!r} is not in the paper suite ({', '.join(known)})")
    results = [run_child(algorithm, args.arm, args.scale, args.iterations) for algorithm in args.cells]
    print(table(results))
    if args.output:
        args.output.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
