"""A new user's everyday commands: counts checked, missing extras as one line, suites listed, no torch
before the arguments are parsed, live status, and the verdicts printed at the end of a run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from adpo_bench.cli import main
from adpo_bench.harness.suite import SuiteError, builtin_suites, load_suite, parse_suite
from adpo_bench.store.layout import RUNNING, ResultStore

from .helpers import tiny_cell, write_suite


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("adpo-bench: error: ")
    return err[0]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["evaluate", "hopper-medium-bc", "--episodes", "0"], "--episodes must be >= 1, got 0"),
        (["evaluate", "hopper-medium-bc", "--threads", "0"], "--threads must be >= 1, got 0"),
        (["evaluate", "hopper-medium-bc", "--seed", "-1"], "--seed must be >= 0, got -1"),
        (["evaluate", "hopper-medium-bc", "--protocol", "dppo", "--envs", "0"], "--envs must be >= 1, got 0"),
        (["evaluate", "hopper-medium-bc", "--protocol", "dppo", "--window", "0"], "--window must be >= 1, got 0"),
        (
            ["checkpoint", "import", "w.pt", "--task", "hopper", "--normalization", "n.npz", "--name", "x"]
            + ["--denoising-steps", "0"],
            "--denoising-steps must be >= 1, got 0",
        ),
        (["pretrain", "hopper", "--updates", "0"], "--updates must be >= 1, got 0"),
        (["pretrain", "hopper", "--threads", "-2"], "--threads must be >= 1, got -2"),
        (["run", "--all", "--workers", "0"], "--workers must be >= 1, got 0"),
        (["run", "--all", "--threads", "0"], "--threads must be >= 1, got 0"),
        (["run", "--seeds", "0", "-3"], "--seeds must be >= 0, got -3"),
        (["cell", "run", "somewhere", "--threads", "0"], "--threads must be >= 1, got 0"),
    ],
)
def test_a_count_below_its_least_value_is_a_one_line_error(argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert _error_line(capsys) == f"adpo-bench: error: {message}"
    assert list(tmp_path.iterdir()) == []  # refused before anything was written


@pytest.mark.parametrize(
    "blocked, argv, extra",
    [
        ("stable_baselines3", ["data", "make", "hopper-medium"], "behaviour"),
        ("robosuite", ["data", "make", "lift-mh"], "manipulation"),
        ("gymnasium_robotics", ["data", "make", "fetch-push-expert"], "robotics"),
        ("ray", ["run", "--all", "--suite", "smoke", "--executor", "ray"], "ray"),
        ("submitit", ["run", "--all", "--suite", "smoke", "--executor", "slurm"], "slurm"),
    ],
)
def test_a_missing_extra_is_one_line_naming_its_pip_install(blocked, argv, extra, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, blocked, None)  # `import blocked` now raises ImportError
    where = ["--root", str(tmp_path / "data")] if argv[0] == "data" else ["--results", str(tmp_path / "r")]
    assert main([*argv, *where]) == 2
    assert f"pip install 'adpo-bench[{extra}]'" in _error_line(capsys)


@pytest.mark.parametrize(
    "blocked, task, extra",
    [
        ("robosuite", "lift", "manipulation"),
        ("gymnasium_robotics", "fetch-push", "robotics"),
        ("gymnasium_robotics", "pen", "robotics"),
    ],
)
def test_a_task_without_its_extra_is_listed_as_unavailable(blocked, task, extra, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, blocked, None)
    assert main(["list", "tasks"]) == 0
    line = next(line for line in capsys.readouterr().out.splitlines() if line.strip().startswith(f"{task} "))
    assert "unavailable here" in line and f"adpo-bench[{extra}]" in line
    assert ("beyond the study" in line) == (task != "lift")


def _imports_torch(*argv: str) -> tuple[bool, str]:
    code = (
        "import sys\nfrom adpo_bench.cli import main\n"
        f"try:\n    main({list(argv)!r})\nexcept SystemExit:\n    pass\n"
        "print('torch imported' if 'torch' in sys.modules else 'no torch')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return out.strip().endswith("torch imported"), out


def test_help_and_list_suites_do_not_import_torch():
    for argv in (["--help"], ["run", "--help"], ["list", "suites"]):
        imported, out = _imports_torch(*argv)
        assert not imported, (argv, out)
    imported, _ = _imports_torch("list", "optimizers")  # the registries load the plugins, after parsing
    assert imported


def test_list_suites_shows_every_builtin_with_its_size_description_and_expected_time(capsys):
    assert main(["list", "suites"]) == 0
    out = capsys.readouterr().out
    for name in builtin_suites():
        suite = load_suite(name)
        assert suite.description and suite.expected_time, f"{name}: description and expected_time"
        cells = len(suite.tasks) * len(suite.algorithms) * len(suite.arms) * len(suite.seeds)
        assert f"{name:<24} {cells:>4} cells  {suite.description}" in out
        assert f"expected: {suite.expected_time}" in out
    assert "demo                       60 cells" in out


def test_expected_time_is_a_string_in_the_suite_table():
    raw = {
        "suite": {"name": "t", "tasks": ["reach"], "algorithms": ["dppo"], "optimizers": ["adamw"], "seeds": 1},
    }
    assert parse_suite(raw).expected_time == ""
    raw["suite"]["expected_time"] = "3 min"
    assert parse_suite(raw).expected_time == "3 min"
    raw["suite"]["expected_time"] = 3
    with pytest.raises(SuiteError, match=r"\[suite\]: 'expected_time' must be a string"):
        parse_suite(raw)


def _iteration_row(iteration: int, seconds: float, train_return: float | None) -> dict:
    return {
        "iteration": iteration,
        "env_steps": 80 * iteration,
        "rollout_s": seconds / 4,
        "update_s": 3 * seconds / 4,
        "env_steps_per_s": 80 / seconds,
        "train_return_mean": train_return,
    }


def test_status_shows_a_running_cells_live_iteration_return_and_speed(tmp_path: Path, capsys):
    from adpo_bench.harness.driver import plan_record
    from adpo_bench.harness.plan import plan

    cell, cell_dir = tiny_cell(tmp_path, n_iterations=4, arm="adamw")
    suite = load_suite(str(tmp_path / "tiny.toml"))
    ResultStore(tmp_path / "results").write_plan(suite.name, plan_record(suite, plan(suite)))
    for row in (_iteration_row(1, 2.0, -20.5), _iteration_row(2, 4.0, None)):
        cell_dir.append_iteration(row)
    with cell_dir.lock():  # as the process running the cell holds it
        assert cell_dir.status() == RUNNING
        assert main(["status", "-v", "--results", str(tmp_path / "results")]) == 0
    lines = capsys.readouterr().out.splitlines()
    (line,) = [line for line in lines if cell.relpath in line]
    assert line.split()[0] == "running"
    # the last iteration, the mean of the recent ones' speed, the last training return there was, what is left
    assert line.endswith("iteration 2/4, 3.0 s/it (30 env steps/s), training return -20.5, ~6 s of iterations left")
    assert "pending" in " ".join(lines)  # the other cells, listed with -v


def test_run_prints_the_verdict_table_at_the_end(tmp_path: Path, capsys):
    suite = write_suite(tmp_path, n_iterations=2)
    argv = ["run", "--suite", str(suite), "--results", str(tmp_path / "r"), "--seeds", "0", "--quiet"]
    assert main(argv) == 0
    out = capsys.readouterr().out.splitlines()
    head = next(i for i, line in enumerate(out) if line.startswith("tiny: adapg against adamw"))
    assert out[head + 1].split()[:5] == ["task", "algorithm", "adamw", "adapg", "verdict"]
    row = out[head + 2].split()
    assert row[:2] == ["reach†", "dppo"] and "PoI" in out[head + 2] and "(1v1)" in out[head + 2]
    assert out[-1].startswith("leaderboard: ") and out[-1].endswith("README.md")
