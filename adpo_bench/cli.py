"""``adpo-bench``: list plugins, run suites, show status, regenerate leaderboards, make data, pre-train."""

from __future__ import annotations

import argparse
import os
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from adpo_bench.executors.base import Executor

DEFAULT_SUITE = "demo"
RESULTS_ENV = "ADPO_BENCH_RESULTS"


class CliError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


def _results(args: argparse.Namespace) -> Path:
    return Path(args.results or os.environ.get(RESULTS_ENV, "results"))


# --- list ----------------------------------------------------------------------------------
def cmd_list(args: argparse.Namespace) -> int:
    from adpo_bench import registry

    kinds = [args.kind] if args.kind else list(registry.ALL)
    for kind in kinds:
        reg = registry.ALL[kind]
        problems = reg.problems()
        print(f"{kind}:")
        for name in reg.names():
            origin = reg.distribution(name)
            note = f"  [unusable: {problems[name]}]" if name in problems else ""
            print(f"  {name:<24} ({origin}){note}")
    return 0


# --- run -----------------------------------------------------------------------------------
def _executor(args: argparse.Namespace, workers: int) -> Executor:
    from adpo_bench import registry

    factory = registry.executors.get(args.executor)
    options = dict(opt.split("=", 1) for opt in args.executor_option)
    return factory(workers=workers, threads=args.threads, **options)


def cmd_run(args: argparse.Namespace) -> int:
    from adpo_bench.harness.driver import run_suite
    from adpo_bench.harness.plan import plan, select
    from adpo_bench.harness.suite import load_suite
    from adpo_bench.report.leaderboard import write_leaderboard
    from adpo_bench.store.layout import ResultStore

    filters = (args.algorithm, args.optimizer, args.task, args.seeds)
    if not args.all and not any(filters):
        raise CliError("nothing selected: pass --all, or --algorithm/--optimizer/--task/--seeds to pick cells")
    suite = load_suite(args.suite)
    workers = args.workers if args.workers is not None else int(suite.execution["workers"])
    if workers < 1:
        raise CliError(f"--workers must be >= 1, got {workers}")
    cells = plan(suite)
    chosen = select(cells, algorithms=args.algorithm, arms=args.optimizer, tasks=args.task, seeds=args.seeds)
    store = ResultStore(_results(args))
    executor = _executor(args, workers)
    report = run_suite(
        suite,
        store,
        chosen,
        cells,
        executor,
        rerun_failed=args.rerun_failed,
        rerun_done=args.rerun_done,
        progress=not args.quiet,
    )
    skipped = ", ".join(f"{n} {s}" for s, n in sorted(report.skipped.items())) or "none"
    print(
        f"{suite.name}: {report.selected} of {report.planned} cells selected; ran {report.succeeded}, "
        f"failed {len(report.failed)}, skipped {skipped}"
    )
    for label, error in report.failed:
        print(f"  failed: {label}: {error}")
    if not args.no_leaderboard:
        folder = write_leaderboard(store, suite.name, args.leaderboards)
        print(f"leaderboard: {folder / 'README.md'}")
    return 1 if report.failed else 0


def cmd_cell_run(args: argparse.Namespace) -> int:
    from adpo_bench.harness.run_cell import run_cell
    from adpo_bench.store.layout import CellDir

    cell_dir = CellDir(args.path)
    if not cell_dir.cell_json.exists():
        raise CliError(f"{args.path} is not a prepared cell (no cell.json)")
    summary = run_cell(cell_dir, threads=args.threads, progress_bar=sys.stderr.isatty())
    print(f"done: final return {summary.get('final_return')}")
    return 0


# --- status --------------------------------------------------------------------------------
def cmd_status(args: argparse.Namespace) -> int:
    from adpo_bench.store.layout import STATUSES, ResultStore

    store = ResultStore(_results(args))
    suites = [args.suite] if args.suite else store.suites()
    if not suites:
        print(f"no suites under {store.root}")
        return 0
    for suite in suites:
        cells = store.planned_cells(suite)
        if not cells:
            raise CliError(f"no plan for suite {suite!r} under {store.root}")
        counts: Counter[str] = Counter()
        lines = []
        for record, cell_dir in cells:
            status = cell_dir.status()
            counts[status] += 1
            if args.verbose or status in ("failed", "running", "partial"):
                extra = ""
                if status == "failed":
                    extra = f": {(cell_dir.failure() or {}).get('error', '')}"
                curve = cell_dir.curve() if status != "pending" else []
                if curve:
                    extra += f" (evals {len(curve)}, last return {curve[-1]['eval_return_mean']:.2f})"
                lines.append(f"  {status:<8} {record['relpath']}{extra}")
        print(f"{suite}: " + ", ".join(f"{counts[s]} {s}" for s in STATUSES if counts[s]))
        print("\n".join(lines)) if lines else None
    return 0


# --- leaderboard ---------------------------------------------------------------------------
def cmd_leaderboard(args: argparse.Namespace) -> int:
    from adpo_bench.report.leaderboard import write_leaderboard
    from adpo_bench.store.layout import ResultStore

    store = ResultStore(_results(args))
    suites = args.suite or store.suites()
    if not suites:
        raise CliError(f"no results under {store.root}; run a suite first")
    for suite in suites:
        folder = write_leaderboard(store, suite, args.output)
        print(f"{suite}: {folder / 'README.md'}")
    return 0


# --- data and pretrain ---------------------------------------------------------------------
def cmd_data_make(args: argparse.Namespace) -> int:
    from adpo_bench.datasets import MAKERS

    if args.name not in MAKERS:
        import difflib

        close = difflib.get_close_matches(args.name, MAKERS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise CliError(f"unknown data set {args.name!r}{hint} (known: {', '.join(sorted(MAKERS))})")
    maker = MAKERS[args.name]
    manifest = None if args.force else _made_dataset(maker.dataset_id, args.root)
    if manifest is not None:
        print(f"{maker.dataset_id}: already made (--force to remake)")
    else:
        manifest = maker.make(args.root, progress=not args.quiet)
    print(
        f"{manifest['dataset_id']}: {manifest['total_episodes']} episodes, {manifest['total_steps']} steps, "
        f"sha256 {manifest['sha256']}"
    )
    return 0


def _made_dataset(dataset_id: str, root: str | None) -> dict[str, Any] | None:
    """The manifest of an already made data set whose data still matches its sha256, else None."""
    from adpo_bench.datasets.minari_io import DatasetError, check_intact, read_manifest

    manifest = read_manifest(dataset_id, root)
    if manifest is None:
        return None
    try:
        check_intact(dataset_id, manifest, root)
    except DatasetError:
        return None
    return manifest


def cmd_data_list(args: argparse.Namespace) -> int:
    from adpo_bench.datasets import MAKERS
    from adpo_bench.datasets.minari_io import read_manifest

    for name, maker in sorted(MAKERS.items()):
        manifest = read_manifest(maker.dataset_id, args.root)
        state = f"made, sha256 {manifest['sha256'][:12]}…" if manifest else "not made"
        print(f"  {name:<20} {maker.dataset_id:<32} {state}  — {maker.description}")
    return 0


def cmd_pretrain(args: argparse.Namespace) -> int:
    import torch

    from adpo_bench import registry
    from adpo_bench.datasets.minari_io import load_transitions
    from adpo_bench.policy.pretrain import config_for, pretrain

    torch.set_num_threads(args.threads)
    task = registry.tasks.get(args.task)
    dataset = args.dataset or task.dataset
    if dataset is None:
        raise CliError(f"task {args.task!r} names no data set; pass --dataset")
    data = load_transitions(dataset, root=args.root, download=args.download)
    overrides = {"n_updates": args.updates, "seed": args.seed}
    config = config_for(task, **{k: v for k, v in overrides.items() if v is not None})
    output = Path(args.output or f"{args.task}-pretrained.safetensors")
    command = " ".join(
        [
            "adpo-bench",
            "pretrain",
            args.task,
            "--dataset",
            dataset,
            "--updates",
            str(config.n_updates),
            "--seed",
            str(config.seed),
        ]
    )
    _, sha = pretrain(task, data, output, config, provenance={"command": command}, progress=not args.quiet)
    print(f"{output}: sha256 {sha}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    import torch

    from adpo_bench.harness.evaluate import evaluate_checkpoint

    torch.set_num_threads(args.threads)
    result = evaluate_checkpoint(args.checkpoint, episodes=args.episodes, seed=args.seed)
    normalized = result["normalized_score"]
    extra = f", normalised {100 * normalized:.1f}" if normalized is not None else ""
    if result["success_rate"] is not None:
        extra += f", success {result['success_rate']:.2f}"
    print(
        f"{result['checkpoint']} on {result['task']}: return {result['return_mean']:.1f} ± "
        f"{result['return_std']:.1f} over {result['episodes']} episodes (mean length "
        f"{result['episode_length_mean']:.0f}){extra}"
    )
    return 0


# --- parser --------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="adpo-bench", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="list registered tasks, algorithms, optimizers, checkpoints, executors")
    p.add_argument("kind", nargs="?", choices=["tasks", "algorithms", "optimizers", "checkpoints", "executors"])
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("run", help="run the cells of a suite")
    p.add_argument("--all", action="store_true", help="every cell of the suite")
    p.add_argument(
        "--suite", default=DEFAULT_SUITE, help=f"built-in suite name or .toml path (default {DEFAULT_SUITE})"
    )
    p.add_argument("--algorithm", nargs="+", help="only these algorithms")
    p.add_argument("--optimizer", nargs="+", help="only these optimizer arms")
    p.add_argument("--task", nargs="+", help="only these tasks")
    p.add_argument("--seeds", nargs="+", type=int, help="only these seeds")
    p.add_argument("--results", help=f"result store (default ${RESULTS_ENV} or ./results)")
    p.add_argument("--workers", type=int, help="cells run at once (default: the suite's execution.workers, else 1)")
    p.add_argument("--threads", type=int, help="torch threads per cell (default 1)")
    p.add_argument("--executor", default="local", help="executor plugin (local, slurm, ray, …)")
    p.add_argument("--executor-option", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--rerun-failed", action="store_true", help="run failed cells again")
    p.add_argument("--rerun-done", action="store_true", help="run finished cells again from scratch")
    p.add_argument("--leaderboards", default="leaderboards", help="where to write the leaderboard")
    p.add_argument("--no-leaderboard", action="store_true", help="do not regenerate the leaderboard")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("status", help="cells pending / running / partial / done / failed")
    p.add_argument("--suite")
    p.add_argument("--results")
    p.add_argument("-v", "--verbose", action="store_true", help="list every cell")
    p.set_defaults(func=cmd_status)

    p = sub.add_parser("leaderboard", help="regenerate leaderboards from the result store")
    p.add_argument("--suite", nargs="+")
    p.add_argument("--results")
    p.add_argument("--output", default="leaderboards")
    p.set_defaults(func=cmd_leaderboard)

    p = sub.add_parser("cell", help="one cell (used by executors)")
    cell_sub = p.add_subparsers(dest="cell_command", required=True)
    q = cell_sub.add_parser("run", help="run or resume the prepared cell in PATH")
    q.add_argument("path")
    q.add_argument("--threads", type=int)
    q.set_defaults(func=cmd_cell_run)

    p = sub.add_parser("data", help="demonstration data sets")
    data_sub = p.add_subparsers(dest="data_command", required=True)
    q = data_sub.add_parser("make", help="make a data set offline")
    q.add_argument("name")
    q.add_argument("--root", help="data root (default $ADPO_BENCH_DATA or ~/.cache/adpo_bench/datasets)")
    q.add_argument("--quiet", action="store_true")
    q.add_argument("--force", action="store_true", help="remake a data set that is already made")
    q.set_defaults(func=cmd_data_make)
    q = data_sub.add_parser("list", help="data sets the project can make")
    q.add_argument("--root")
    q.set_defaults(func=cmd_data_list)

    p = sub.add_parser("evaluate", help="evaluate a registered checkpoint as it is")
    p.add_argument("checkpoint")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("pretrain", help="pre-train a diffusion policy on a data set by behaviour cloning")
    p.add_argument("task")
    p.add_argument("--dataset", help="data set id (default: the task's), e.g. mujoco/hopper/medium-v0")
    p.add_argument("--download", action="store_true", help="fetch the data set from Minari's remote if missing")
    p.add_argument("--root", help="data root")
    p.add_argument("--updates", type=int, help="gradient updates (default: the task's)")
    p.add_argument("--seed", type=int)
    p.add_argument("--output", help="output .safetensors file")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1: batch 128 gains little from more)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_pretrain)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from adpo_bench.checkpoints.io import CheckpointError
    from adpo_bench.datasets.minari_io import DatasetError
    from adpo_bench.harness.suite import SuiteError
    from adpo_bench.registry import RegistryError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (
        CliError,
        RegistryError,
        SuiteError,
        DatasetError,
        CheckpointError,
        PermissionError,
        FileNotFoundError,
    ) as exc:
        message = exc.args[0] if isinstance(exc, LookupError) and exc.args else str(exc)
        print(f"adpo-bench: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "adpo-bench: interrupted; finished work is kept and running cells resume from their checkpoint",
            file=sys.stderr,
        )
        return 130
