"""``adpo-bench``: list plugins, run suites, show status, regenerate leaderboards, make data, pre-train."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections import Counter
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from adpo_bench.executors.base import Executor
    from adpo_bench.store.layout import CellDir, ResultStore

DEFAULT_SUITE = "demo"
RESULTS_ENV = "ADPO_BENCH_RESULTS"
EXECUTOR_ARGUMENTS = ("workers", "threads")  # every executor gets these from --workers and --threads


class CliError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


# The least value of every count a command takes, by its argparse dest; None (not given) passes.
COUNT_MINIMUMS = {
    "workers": 1,
    "threads": 1,
    "episodes": 1,
    "envs": 1,
    "window": 1,
    "updates": 1,
    "denoising_steps": 1,
    "seed": 0,
    "seeds": 0,
    "rerun": 0,
}


def check_counts(args: argparse.Namespace) -> None:
    """Refuse a count below its least value (``--episodes 0``) before the command starts."""
    for dest, least in COUNT_MINIMUMS.items():
        value = getattr(args, dest, None)
        for number in value if isinstance(value, list) else [value]:
            if number is not None and number < least:
                flag = "--" + dest.replace("_", "-")
                raise CliError(f"{flag} must be >= {least}, got {number}")


def _results(args: argparse.Namespace) -> Path:
    return Path(args.results or os.environ.get(RESULTS_ENV, "results"))


def _leaderboards(folder: str | None, store: ResultStore) -> Path:
    """The folder the user named, else the store's own ``<results>/leaderboards``; :class:`CliError` when a
    file stands where it or a folder above it must be (checked before any cell runs)."""
    path = Path(folder) if folder else store.leaderboards()
    for above in (path, *path.parents):
        if above.exists():
            if not above.is_dir():
                raise CliError(f"leaderboard folder {path}: {above} is a file, not a folder")
            break
    return path


# --- list ----------------------------------------------------------------------------------
def list_suites() -> None:
    """The built-in suites with their size, description, expected time and what their verdict tables can
    decide; reads TOML, imports no torch."""
    from adpo_bench.harness.suite import builtin_suites, load_suite
    from adpo_bench.report.design import design_lines, table_designs

    print("suites:")
    for name in sorted(builtin_suites()):
        suite = load_suite(name)
        cells = len(suite.tasks) * len(suite.algorithms) * len(suite.arms) * len(suite.seeds)
        print(f"  {name:<24} {cells:>4} cells  {suite.description}")
        if suite.expected_time:
            print(f"  {'':<24} {'':>4}        expected: {suite.expected_time}")
        for line in design_lines(table_designs(suite)):
            print(f"  {'':<24} {'':>4}        {line}")


def cmd_power(args: argparse.Namespace) -> int:
    """What the suite's verdict tables can decide at its seeds, and their power, before anything runs."""
    from adpo_bench.harness.suite import load_suite
    from adpo_bench.report.design import power_report

    print(power_report(load_suite(args.suite)))
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    if args.kind == "suites":
        list_suites()
        return 0
    from adpo_bench import registry
    from adpo_bench.registry import LOCAL
    from adpo_bench.report.study import TASKS as STUDY_TASKS

    kinds = [args.kind] if args.kind else list(registry.ALL)
    for kind in kinds:
        reg = registry.ALL[kind]
        problems = reg.problems()
        print(f"{kind}:")
        for name in reg.names():
            origin = reg.distribution(name)
            note = f"  [unusable: {problems[name]}]" if name in problems else ""
            if kind == "tasks" and not note:
                missing = reg.get(name).missing()
                note = f"  [unavailable here: {missing}]" if missing else ""
                note += "" if name in STUDY_TASKS else "  [beyond the study]"
            print(f"  {name:<24} ({origin}){note}")
        if reg.local_problem():
            print(f"  [{LOCAL} entries unusable: {reg.local_problem()}]")
    if not args.kind:
        list_suites()
    return 0


# --- run -----------------------------------------------------------------------------------
def option_value(text: str) -> bool | int | float | str:
    """An ``--executor-option`` value typed: true/false, an int, a float, else the string itself."""
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def executor_options(executor: str, factory: Any, given: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings as typed keyword arguments the executor accepts."""
    import difflib
    import inspect

    try:
        parameters = dict(inspect.signature(factory).parameters)
    except (TypeError, ValueError):
        parameters = {}
    open_ended = not parameters or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values())
    named = [
        n for n, p in parameters.items() if p.kind is not inspect.Parameter.VAR_KEYWORD and n not in EXECUTOR_ARGUMENTS
    ]
    options: dict[str, Any] = {}
    for text in given:
        key, sep, value = text.partition("=")
        if not sep or not key:
            raise CliError(f"--executor-option {text!r} is not KEY=VALUE")
        if key in EXECUTOR_ARGUMENTS:
            raise CliError(f"--executor-option {key}: set it with --{key}")
        if key in options:
            raise CliError(f"--executor-option {key} is given twice")
        if key not in named and not open_ended:
            close = difflib.get_close_matches(key, named, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            takes = ", ".join(named) or "no options"
            raise CliError(
                f"--executor-option {key}: the {executor} executor takes no such option{hint} (it takes {takes})"
            )
        options[key] = option_value(value)
    from adpo_bench.harness.checks import mistyped_keywords

    for problem in mistyped_keywords(factory, options):
        raise CliError(f"--executor-option {problem}")
    return options


def _executor(args: argparse.Namespace, workers: int) -> Executor:
    from adpo_bench import registry

    factory = registry.executors.get(args.executor)
    options = executor_options(args.executor, factory, args.executor_option)
    return factory(workers=workers, threads=args.threads, **options)


def cmd_run(args: argparse.Namespace) -> int:
    from adpo_bench.harness.driver import RUNNING_ELSEWHERE, run_suite
    from adpo_bench.harness.plan import plan, select
    from adpo_bench.harness.suite import load_suite
    from adpo_bench.report.leaderboard import write_leaderboard
    from adpo_bench.report.terminal import suite_verdicts
    from adpo_bench.store.layout import ResultStore

    filters = (args.algorithm, args.optimizer, args.task, args.seeds)
    if not args.all and not any(filters):
        raise CliError("nothing selected: pass --all, or --algorithm/--optimizer/--task/--seeds to pick cells")
    _check_loggers(args.logger)
    suite = load_suite(args.suite)  # a suite's own execution.workers is checked as it is read
    workers = args.workers if args.workers is not None else int(suite.execution["workers"])
    cells = plan(suite)
    chosen = select(cells, algorithms=args.algorithm, arms=args.optimizer, tasks=args.task, seeds=args.seeds)
    store = ResultStore(_results(args))
    # a folder the user named is checked before any cell runs; the store's own with the store
    boards = _leaderboards(args.leaderboards, store) if args.leaderboards and not args.no_leaderboard else None
    executor = _executor(args, workers)
    with _loggers_for_this_run(args.logger):
        report = run_suite(
            suite,
            store,
            chosen,
            cells,
            executor,
            rerun_failed=args.rerun_failed,
            rerun_done=args.rerun_done,
            progress=not args.quiet,
            on_start=lambda: _say_what_the_verdicts_can_decide(suite, quiet=args.quiet),
        )
    skipped = ", ".join(f"{n} {s}" for s, n in sorted(report.skipped.items())) or "none"
    diverged = f" ({report.diverged} diverged)" if report.diverged else ""
    print(
        f"{suite.name}: {report.selected} of {report.planned} cells selected; ran {report.succeeded}{diverged}, "
        f"failed {len(report.failed)}, skipped {skipped}"
    )
    for label, error in report.failed:
        print(f"  failed: {label}: {error}")
    if report.skipped[RUNNING_ELSEWHERE]:
        print(f"  {report.skipped[RUNNING_ELSEWHERE]} cell(s) {RUNNING_ELSEWHERE}: another process holds them")
    if not args.no_leaderboard:
        folder = write_leaderboard(store, suite.name, boards or _leaderboards(None, store))
        print(suite_verdicts(store, suite.name))
        print(f"leaderboard: {folder / 'README.md'}")
    return 1 if report.failed else 0


def _check_loggers(names: list[str]) -> None:
    from adpo_bench import registry

    for name in names:
        registry.loggers.get(name)


@contextlib.contextmanager
def _loggers_for_this_run(names: list[str]) -> Iterator[None]:
    """Hand this run's cells (and the worker processes they run in) the loggers named on the command line."""
    from adpo_bench.loggers import LOGGERS_ENV

    before = os.environ.get(LOGGERS_ENV)
    if names:
        os.environ[LOGGERS_ENV] = ",".join(names)
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(LOGGERS_ENV, None)
        else:
            os.environ[LOGGERS_ENV] = before


def _say_what_the_verdicts_can_decide(suite: Any, *, quiet: bool) -> None:
    from adpo_bench.report.design import design_lines, table_designs, undecidable_warning

    designs = table_designs(suite)  # each simulates its power: once per run
    warning = undecidable_warning(suite, designs)
    if warning is not None:
        print(warning, file=sys.stderr)
    if not quiet:
        print("\n".join(design_lines(designs)), flush=True)


def cmd_cell_run(args: argparse.Namespace) -> int:
    from adpo_bench.executors.base import BUSY_EXIT
    from adpo_bench.harness.run_cell import run_cell
    from adpo_bench.store.layout import CellBusy, CellDir

    cell_dir = CellDir(args.path)
    if not cell_dir.cell_json.exists():
        raise CliError(f"{args.path} is not a prepared cell (no cell.json)")
    try:
        summary = run_cell(cell_dir, threads=args.threads, progress_bar=sys.stderr.isatty())
    except CellBusy as exc:
        print(f"adpo-bench: {exc}", file=sys.stderr)
        return BUSY_EXIT
    divergence = summary.get("diverged")
    if divergence:
        print(f"diverged at iteration {divergence['iteration']} ({divergence['quantity']} is {divergence['value']})")
    else:
        print(f"done: final return {summary.get('final_return')}")
    return 0


# --- status --------------------------------------------------------------------------------
def _n_iterations(cell_dir: CellDir) -> int | None:
    """The cell's planned iterations, None when its cell.json cannot say (status goes on regardless)."""
    from adpo_bench.fileio import CorruptFile

    try:
        return int(cell_dir.read_cell()["cell"]["config"]["budget"]["n_iterations"])
    except (CorruptFile, OSError, KeyError, TypeError, ValueError):
        return None


def cmd_status(args: argparse.Namespace) -> int:
    from adpo_bench.harness.watch import live_iteration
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
            if args.verbose or status in ("failed", "running", "partial", "diverged"):
                extra = ""
                if status == "failed":
                    extra = f": {(cell_dir.failure() or {}).get('error', '')}"
                if status == "diverged":
                    divergence = cell_dir.divergence() or {}
                    extra = f": at iteration {divergence.get('iteration')} ({divergence.get('quantity')})"
                if status in ("running", "partial"):
                    live = live_iteration(cell_dir.iterations(), _n_iterations(cell_dir))
                    extra += f": {live.text()}" if live else ""
                curve = cell_dir.curve() if status != "pending" else []
                if curve:
                    extra += f" (evals {len(curve)}, last return {curve[-1]['eval_return_mean']:.2f})"
                lines.append(f"  {status:<8} {record['relpath']}{extra}")
        print(f"{suite}: " + ", ".join(f"{counts[s]} {s}" for s in STATUSES if counts[s]))
        print("\n".join(lines)) if lines else None
    return 0


# --- leaderboard ---------------------------------------------------------------------------
def cmd_leaderboard(args: argparse.Namespace) -> int:
    from adpo_bench.report.collect import collect
    from adpo_bench.report.leaderboard import dirty_text, write_leaderboard
    from adpo_bench.store.layout import ResultStore

    store = ResultStore(_results(args))
    suites = args.suite or store.suites()
    if not suites:
        raise CliError(f"no results under {store.root}; run a suite first")
    for suite in suites:
        folder = write_leaderboard(store, suite, _leaderboards(args.output, store))
        print(f"{suite}: {folder / 'README.md'}")
        dirty = dirty_text(collect(store, suite))
        if dirty is not None:
            print(f"  {dirty}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """A rerun against a committed store: bit for bit where the same, statistically where not."""
    from adpo_bench.report.compare import compare_suite
    from adpo_bench.store.layout import ResultStore

    rerun, committed = ResultStore(_results(args)), ResultStore(args.against)
    suites = args.suite or [s for s in rerun.suites() if s in committed.suites()]
    if not suites:
        raise CliError(f"no suite has results under both {rerun.root} and {committed.root}")
    equal = True
    for suite in suites:
        comparison = compare_suite(rerun, committed, suite)
        print("\n".join(comparison.lines()))
        equal = equal and comparison.verdicts_equal
    return 0 if equal else 1


def cmd_merge(args: argparse.Namespace) -> int:
    """Stores from several machines or cluster jobs into one (adpo_bench/store/merge.py states the rule)."""
    from adpo_bench.store.layout import ResultStore
    from adpo_bench.store.merge import merge_stores

    sources = [ResultStore(path) for path in args.results]
    for source in sources:
        if not source.suites():
            raise CliError(f"no results under {source.root}")
    report = merge_stores(sources, ResultStore(args.into))
    print(
        f"merged into {args.into}: {report.copied} cell(s) copied, {report.same} already there with the same outcome, "
        f"{report.unfinished} unfinished left out; suites {', '.join(report.suites)}"
    )
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from adpo_bench.store.bundle import export_bundle
    from adpo_bench.store.layout import ResultStore

    path = export_bundle(ResultStore(_results(args)), args.suite, args.output, with_checkpoints=args.with_checkpoints)
    print(f"{args.suite}: {path}")
    return 0


def cmd_verify(args: argparse.Namespace) -> int:
    """Check every hash of a bundle; with ``--rerun K`` rerun K of its cells here and compare their curves."""
    import tempfile

    from adpo_bench.store.bundle import open_bundle

    with tempfile.TemporaryDirectory(prefix="adpo-bench-verify-") as scratch:
        bundle = open_bundle(args.bundle, Path(scratch) / "results")
        print(f"{args.bundle}: suite {bundle.suite}, {len(bundle.files)} files, every sha256 matches its manifest")
        if not args.rerun:
            return 0
        from adpo_bench.harness.verify import DIFFERS, rerun_cells

        results = rerun_cells(bundle, args.rerun, Path(scratch) / "rerun", seed=args.seed)
        for result in results:
            print(f"  {result.label}: {result.outcome} ({result.detail})")
        return 1 if any(r.outcome == DIFFERS for r in results) else 0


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


def cmd_data_fetch(args: argparse.Namespace) -> int:
    from adpo_bench.datasets.minari_io import fetch_dataset

    target = fetch_dataset(args.dataset_id, root=args.root)
    print(f"{args.dataset_id}: in {target}")
    return 0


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
    from adpo_bench.datasets.loading import load_demonstrations
    from adpo_bench.policy.pretrain import config_for, pretrain

    torch.set_num_threads(args.threads)
    task = registry.tasks.get(args.task)
    dataset = args.dataset or task.dataset
    if dataset is None:
        raise CliError(f"task {args.task!r} names no data set; pass --dataset")
    data = load_demonstrations(dataset, root=args.root, download=args.download)
    dims = (data.observations.shape[1], data.actions.shape[1])
    if dims != (task.obs_dim, task.act_dim):
        raise CliError(
            f"data set {dataset!r} has (obs, action) dims {dims}, but task {args.task!r} needs "
            f"{(task.obs_dim, task.act_dim)}"
        )
    overrides = {"n_updates": args.updates, "seed": args.seed}
    config = config_for(task, **{k: v for k, v in overrides.items() if v is not None})
    if args.register is not None:
        from adpo_bench.checkpoints import local

        _check_registrable(args.register, args.output)
        output = local.staging_path(args.register)
    else:
        output = Path(args.output or f"{args.task}-pretrained.safetensors")
    words = ["adpo-bench", "pretrain", args.task, "--dataset", dataset, "--updates", str(config.n_updates)]
    words += ["--seed", str(config.seed)] + (["--register", args.register] if args.register else [])
    command = " ".join(words)
    _, sha = pretrain(task, data, output, config, provenance={"command": command}, progress=not args.quiet)
    if args.register is not None:
        spec = local.register(args.register, output, task=task.name, dataset=dataset, rebuild=command)
        output = spec.path
    print(f"{output}: sha256 {sha}")
    if args.register is not None:
        print(f"registered checkpoint {args.register!r} for task {task.name!r}")
    return 0


def _check_registrable(name: str, output: str | None) -> None:
    from adpo_bench import registry
    from adpo_bench.names import check_name

    check_name(name, "checkpoint name", "--register")
    if output is not None:
        raise CliError("--register keeps the file in the local checkpoint folder; leave out --output")
    if name in registry.checkpoints and registry.checkpoints.distribution(name) != registry.LOCAL:
        raise CliError(
            f"checkpoint {name!r} is already registered by {registry.checkpoints.distribution(name)}; pick another name"
        )


def cmd_evaluate(args: argparse.Namespace) -> int:
    import torch

    from adpo_bench.harness.evaluate import evaluate_checkpoint

    torch.set_num_threads(args.threads)
    if args.protocol == "dppo":
        if args.episodes is not None:
            raise CliError(
                "--episodes is for the default protocol; --protocol dppo counts the episodes that finish "
                "inside its window: set --envs and --window"
            )
        if args.envs < 1 or args.window < 1:
            raise CliError(f"--envs and --window must be >= 1, got {args.envs} and {args.window}")
        result = evaluate_checkpoint(
            args.checkpoint, seed=args.seed, protocol="dppo", n_envs=args.envs, window=args.window
        )
        how = f" (dppo protocol: the episodes finished within {args.window} chunk steps of {args.envs} envs)"
    else:
        episodes = 20 if args.episodes is None else args.episodes
        if episodes < 1:
            raise CliError(f"--episodes must be >= 1, got {episodes}")
        result = evaluate_checkpoint(args.checkpoint, episodes=episodes, seed=args.seed)
        how = ""
    if result["return_mean"] is None:
        print(f"{result['checkpoint']} on {result['task']}: no episode finished{how}; widen --window")
        return 1
    normalized = result["normalized_score"]
    extra = f", normalised {100 * normalized:.1f}" if normalized is not None else ""
    if result["success_rate"] is not None:
        extra += f", success {result['success_rate']:.2f}"
    print(
        f"{result['checkpoint']} on {result['task']}: return {result['return_mean']:.1f} ± "
        f"{result['return_std']:.1f} over {result['episodes']} episodes (mean length "
        f"{result['episode_length_mean']:.0f}){extra}{how}"
    )
    return 0


def cmd_checkpoint_import(args: argparse.Namespace) -> int:
    import shlex

    from adpo_bench import registry
    from adpo_bench.checkpoints.importer import attribute_name, import_policy
    from adpo_bench.names import check_name

    name = check_name(args.name, "checkpoint name", "--name")
    task = registry.tasks.get(args.task)
    output = Path(args.output or f"{name}.safetensors")
    if output.exists() and not args.force:
        raise CliError(f"{output} exists; pass --force to replace it, or --output another file")
    given = [args.weights, "--task", task.name, "--normalization", args.normalization, "--name", name]
    given += ["--from", args.source, "--denoising-steps", str(args.denoising_steps)]
    given += ["--activation", args.activation] if args.activation else []
    given += ["--denoised-clip", str(args.denoised_clip)] if args.denoised_clip != 1.0 else []
    command = shlex.join(["adpo-bench", "checkpoint", "import", *given])
    done = import_policy(
        args.weights,
        args.normalization,
        task,
        output,
        layout=args.source,
        activation=args.activation,
        denoising_steps=args.denoising_steps,
        denoised_clip=args.denoised_clip,
        provenance={"command": command, "dataset": args.dataset, "name": name, "task": task.name},
    )
    c = done.config
    body = "residual" if c.residual else "plain"
    encoder = f", observation encoder {list(c.cond_mlp_dims)}" if c.cond_mlp_dims else ""
    print(f"{done.path}: sha256 {done.sha256}")
    print(
        f"  ε-network: {body} MLP {list(c.mlp_dims)}, time features {c.time_dim}, {c.activation}{encoder}; "
        f"K = {c.denoising_steps}; obs {c.obs_dim}, action {c.act_dim} × {c.horizon}"
        + (f"; {done.ignored_keys} non-network entries ignored" if done.ignored_keys else "")
    )
    if done.eps_max_delta is not None:
        print(f"  ε check against the {done.layout} source's own forward pass: max |Δ| {done.eps_max_delta:.2g}")
    else:
        print("  ε check: the file reads back as the network written (no source forward pass for this layout)")
    attribute = attribute_name(name)
    print("register it: in your plugin's pyproject.toml")
    print('  [project.entry-points."adpo_bench.checkpoints"]')
    print(f'  {name} = "your_package:{attribute}"')
    print(f"and in your_package/__init__.py, beside {done.path.name} (with Path and adpo_bench.specs.CheckpointSpec):")
    print(
        f"  {attribute} = CheckpointSpec(name={name!r}, task={task.name!r}, "
        f"path=Path(__file__).parent / {done.path.name!r}, sha256={done.sha256!r}, "
        f"dataset={args.dataset!r}, rebuild={command!r})"
    )
    return 0


# --- check ---------------------------------------------------------------------------------
def cmd_check(args: argparse.Namespace) -> int:
    import torch

    from adpo_bench import conformance, registry

    torch.set_num_threads(1)
    chosen = conformance.items(args.names, [args.kind] if args.kind else conformance.KINDS)
    executors = [name for kind, name in chosen if kind == "executors"]
    options: dict[str, Any] = {}
    if args.executor_option:
        if len(executors) != 1:
            raise CliError("--executor-option needs one executor checked, e.g. `check slurm --executor-option …`")
        options = executor_options(executors[0], registry.executors.get(executors[0]), args.executor_option)
    counts: Counter[str] = Counter()
    for kind, name in chosen:
        result = conformance.check(kind, name, executor_options=options)
        counts[result.status] += 1
        print(result.line(), flush=True)
    print(", ".join(f"{counts[s]} {s.lower()}" for s in (conformance.OK, conformance.FAILED, conformance.SKIPPED)))
    return 1 if counts[conformance.FAILED] else 0


# --- parser --------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="adpo-bench", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="list registered tasks, algorithms, optimizers, checkpoints, executors; suites")
    p.add_argument(
        "kind", nargs="?", choices=["tasks", "algorithms", "optimizers", "checkpoints", "executors", "suites"]
    )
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
    p.add_argument(
        "--threads", type=int, help="torch threads per cell (default: the available cores ÷ --workers, at least 1)"
    )
    p.add_argument("--executor", default="local", help="executor plugin (local, slurm, ray, …)")
    p.add_argument("--executor-option", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--rerun-failed", action="store_true", help="run failed cells again")
    p.add_argument("--rerun-done", action="store_true", help="run finished cells again from scratch")
    p.add_argument("--leaderboards", help="where to write the leaderboard (default: <results>/leaderboards)")
    p.add_argument("--no-leaderboard", action="store_true", help="do not regenerate the leaderboard")
    p.add_argument(
        "--logger", action="append", default=[], metavar="NAME", help="also log to NAME (tensorboard, wandb, …)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("power", help="what a suite's verdict tables can decide at its seeds, and their power")
    p.add_argument("suite", nargs="?", default=DEFAULT_SUITE, help="built-in suite name or .toml path")
    p.set_defaults(func=cmd_power)

    p = sub.add_parser("status", help="cells pending / running / partial / done / failed")
    p.add_argument("--suite")
    p.add_argument("--results")
    p.add_argument("-v", "--verbose", action="store_true", help="list every cell")
    p.set_defaults(func=cmd_status)

    p = sub.add_parser("leaderboard", help="regenerate leaderboards from the result store")
    p.add_argument("--suite", nargs="+")
    p.add_argument("--results")
    p.add_argument(
        "--output",
        help="leaderboards folder (default: <results>/leaderboards; the committed ones: "
        "--results leaderboards/results --output leaderboards)",
    )
    p.set_defaults(func=cmd_leaderboard)

    p = sub.add_parser("compare", help="compare a rerun's results with a committed store, statistically")
    p.add_argument("--results", help=f"the rerun's store (default ${RESULTS_ENV} or ./results)")
    p.add_argument("--against", required=True, help="the store to compare with (e.g. leaderboards/results)")
    p.add_argument("--suite", nargs="+", help="only these suites (default: every suite both stores hold)")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("merge", help="merge result stores from several machines into one")
    p.add_argument("--results", action="append", required=True, help="a store to merge (repeat for each)")
    p.add_argument("--into", required=True, help="the store to merge into (created if absent)")
    p.set_defaults(func=cmd_merge)

    p = sub.add_parser("export", help="pack a suite's finished cells into a bundle anyone can verify")
    p.add_argument("--suite", required=True)
    p.add_argument("--results", help=f"result store (default ${RESULTS_ENV} or ./results)")
    p.add_argument("--output", required=True, help="the bundle file to write (.tar.gz)")
    p.add_argument("--with-checkpoints", action="store_true", help="also pack the cells' checkpoints")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("verify", help="check a bundle's hashes; --rerun K reruns K of its cells here")
    p.add_argument("bundle")
    p.add_argument("--rerun", type=int, default=0, metavar="K", help="cells to rerun and compare (default 0)")
    p.add_argument("--seed", type=int, default=0, help="which cells --rerun draws (default 0)")
    p.set_defaults(func=cmd_verify)

    p = sub.add_parser("check", help="contract tests of registered items, plugins included (one line each)")
    p.add_argument(
        "names", nargs="*", metavar="NAME", help="items to check (KIND:NAME where a name is ambiguous; default: all)"
    )
    p.add_argument("--kind", choices=["tasks", "algorithms", "optimizers", "checkpoints", "executors"])
    p.add_argument("--executor-option", action="append", default=[], metavar="KEY=VALUE", help="for one executor")
    p.set_defaults(func=cmd_check)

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
    q = data_sub.add_parser("fetch", help="download a data set from Minari's remote (needs the network)")
    q.add_argument("dataset_id", help="e.g. D4RL/kitchen/mixed-v2, D4RL/pen/cloned-v2")
    q.add_argument("--root", help="data root (default $ADPO_BENCH_DATA or ~/.cache/adpo_bench/datasets)")
    q.set_defaults(func=cmd_data_fetch)
    q = data_sub.add_parser("list", help="data sets the project can make")
    q.add_argument("--root")
    q.set_defaults(func=cmd_data_list)

    p = sub.add_parser("evaluate", help="evaluate a registered checkpoint as it is")
    p.add_argument("checkpoint")
    p.add_argument(
        "--protocol",
        choices=["episodes", "dppo"],
        default="episodes",
        help="episodes: one full episode per env (default); dppo: the DPPO reference's windowed evaluation",
    )
    p.add_argument("--episodes", type=int, help="episodes (= envs) of the default protocol (default 20)")
    p.add_argument("--envs", type=int, default=40, help="--protocol dppo: parallel envs (default 40, the reference's)")
    p.add_argument("--window", type=int, default=500, help="--protocol dppo: chunk steps in the window (default 500)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("checkpoint", help="pre-trained policy files")
    checkpoint_sub = p.add_subparsers(dest="checkpoint_command", required=True)
    q = checkpoint_sub.add_parser("import", help="convert a policy trained elsewhere into a registrable checkpoint")
    q.add_argument("weights", help="ε-network weights: .safetensors or a torch.save file (state dict, or ema/model)")
    q.add_argument("--task", required=True, help="the registered task the policy acts in")
    q.add_argument("--normalization", required=True, metavar="NPZ", help="obs_min/obs_max/action_min/action_max")
    q.add_argument("--name", required=True, help="the checkpoint's name")
    q.add_argument(
        "--from",
        dest="source",
        choices=["native", "dppo"],
        default="native",
        help="the weights' layout: native (this project's names) or dppo (the DPPO reference's)",
    )
    q.add_argument("--activation", help="the ε-network's activation (default: the task's pre-training one)")
    q.add_argument("--denoising-steps", type=int, default=20, help="K the policy was trained with (default 20)")
    q.add_argument("--denoised-clip", type=float, default=1.0, help="clip of the x0 estimate (default 1.0)")
    q.add_argument("--dataset", default="unknown (imported)", help="what the weights were trained on, for the record")
    q.add_argument("--output", help="the .safetensors file to write (default NAME.safetensors)")
    q.add_argument("--force", action="store_true", help="replace an existing output file")
    q.set_defaults(func=cmd_checkpoint_import)

    p = sub.add_parser("pretrain", help="pre-train a diffusion policy on a data set by behaviour cloning")
    p.add_argument("task")
    p.add_argument("--dataset", help="data set id (default: the task's), e.g. mujoco/hopper/medium-v0")
    p.add_argument("--download", action="store_true", help="fetch the data set from Minari's remote if missing")
    p.add_argument("--root", help="data root")
    p.add_argument("--updates", type=int, help="gradient updates (default: the task's)")
    p.add_argument("--seed", type=int)
    p.add_argument("--output", help="output .safetensors file")
    p.add_argument(
        "--register",
        metavar="NAME",
        help="keep the result as checkpoint NAME of this machine ($ADPO_BENCH_CHECKPOINTS), usable by suites",
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1: batch 128 gains little from more)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_pretrain)
    return parser


def one_line_errors() -> tuple[type[BaseException], ...]:
    """The errors reported as one line with exit status 2. Imported only once something was raised,
    so that a command that needs no torch (``--help``, ``list suites``) never imports it."""
    from adpo_bench.checkpoints.io import CheckpointError
    from adpo_bench.datasets.minari_io import DatasetError
    from adpo_bench.executors.base import ExecutorUnavailable
    from adpo_bench.extras import MissingExtra
    from adpo_bench.fileio import CorruptFile
    from adpo_bench.harness.suite import SuiteError
    from adpo_bench.names import InvalidName, PathEscape
    from adpo_bench.registry import RegistryError
    from adpo_bench.store.bundle import BundleError
    from adpo_bench.store.merge import MergeConflict

    return (
        BundleError,
        MergeConflict,
        CliError,
        RegistryError,
        SuiteError,
        DatasetError,
        CheckpointError,
        CorruptFile,
        InvalidName,
        PathEscape,
        ExecutorUnavailable,
        MissingExtra,
        PermissionError,
        FileNotFoundError,
        NotADirectoryError,
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        check_counts(args)
        return int(args.func(args))
    except KeyboardInterrupt:
        print(
            "adpo-bench: interrupted; finished work is kept and running cells resume from their checkpoint",
            file=sys.stderr,
        )
        return 130
    except Exception as exc:
        if not isinstance(exc, one_line_errors()):
            raise
        message = exc.args[0] if isinstance(exc, LookupError) and exc.args else str(exc)
        if isinstance(exc, NotADirectoryError) and exc.filename:
            message = f"{exc.filename}: a file stands where a folder is needed"
        print(f"adpo-bench: error: {message}", file=sys.stderr)
        return 2
