"""Trust: paths stay inside their roots, inputs are checked before any cell exists, divergence and
corrupt files are outcomes with one-line messages, timings stay out of the byte-checked tables."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from adpo_bench.cli import executor_options, main, option_value
from adpo_bench.executors.base import Job, run_in_process
from adpo_bench.executors.local import LocalExecutor
from adpo_bench.fileio import CorruptFile, append_jsonl, atomic_write_json, remove_stale_temporaries
from adpo_bench.harness.plan import plan, select
from adpo_bench.harness.run_cell import run_cell
from adpo_bench.harness.suite import SuiteError, parse_suite
from adpo_bench.names import InvalidName, PathEscape, inside
from adpo_bench.report.leaderboard import MANIFEST, write_leaderboard
from adpo_bench.store.layout import DIVERGED, PENDING, CellDir, ResultStore

from .helpers import TINY_SUITE, failing_update, tiny_cell, without_timing, write_suite

BASE = {
    "suite": {"name": "t", "tasks": ["reach"], "algorithms": ["dppo"], "optimizers": ["adamw", "adapg"], "seeds": 2},
    "optimizers": {"adamw": {"weight_decay": 0.0}, "adapg": {"omega": 1.2}},
}


def _raw(suite: dict | None = None, **tables) -> dict:
    raw = {"suite": {**BASE["suite"], **(suite or {})}, "optimizers": dict(BASE["optimizers"])}
    raw.update(tables)
    return raw


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("adpo-bench: error: ")
    return err[0]


def _files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*") if p.is_file()}


# --- names and paths ------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["..", ".", "/tmp/elsewhere", "../x", "a/b", "", "-rf", "leaderboards"])
def test_a_suite_name_that_is_not_a_plain_name_is_refused(name):
    with pytest.raises(SuiteError, match="suite x.toml \\[suite\\]"):
        parse_suite(_raw({"name": name}), source="x.toml")


def test_a_suite_named_dot_dot_writes_nothing_outside_the_results(tmp_path: Path, capsys):
    work = tmp_path / "work"
    suite = write_suite(work)
    suite.write_text(suite.read_text().replace('name = "tiny"', 'name = ".."'))
    before = _files(tmp_path)
    assert main(["run", "--all", "--suite", str(suite), "--results", str(work / "r"), "--quiet"]) == 2
    assert "'..' is not a valid name" in _error_line(capsys)
    assert _files(tmp_path) == before


def test_an_arm_that_would_escape_the_store_is_refused_before_anything_is_written(tmp_path: Path, capsys):
    work = tmp_path / "a" / "b" / "c"
    suite = write_suite(work)
    text = suite.read_text().replace('optimizers = ["adamw", "adapg"]', 'optimizers = ["adamw", "../../../escaped"]')
    suite.write_text(text.replace("[optimizers.adapg]", '[optimizers."../../../escaped"]\noptimizer = "adapg"'))
    assert main(["run", "--all", "--suite", str(suite), "--results", str(work / "r"), "--quiet"]) == 2
    assert "optimizer arm name '../../../escaped' is not a valid name" in _error_line(capsys)
    assert not (tmp_path / "escaped").exists() and not (work / "r").exists()


def test_a_sweep_value_that_makes_a_bad_arm_name_is_refused():
    with pytest.raises(SuiteError, match="\\[sweep\\]: arm for omega = '/../x'"):
        parse_suite(_raw(sweep={"arm": "adapg", "parameter": "omega", "values": ["/../x"]}))


def test_inside_refuses_escapes_and_symlinks_out(tmp_path: Path):
    root = tmp_path / "root"
    root.mkdir()
    assert inside(root, "a", "b/c.png") == root / "a" / "b" / "c.png"
    for bad in ("..", "../x", "/etc", "a/../../x", "a//b", ".hidden"):
        with pytest.raises(PathEscape):
            inside(root, bad)
    (root / "link").symlink_to(tmp_path)
    with pytest.raises(PathEscape, match="outside"):
        inside(root, "link", "x")
    with pytest.raises(InvalidName):
        ResultStore(root).suite_dir("..")


def _add_cell(store: ResultStore, suite: str, algorithm: str, arm: str, seed: int = 0, rise: float = 0.1) -> str:
    relpath = f"reach/{algorithm}/{arm}/seed{seed}-000000000000"
    cell = CellDir(store.suite_dir(suite) / relpath)
    cell.path.mkdir(parents=True)
    curve = [
        {"iteration": i, "env_steps": 100 * i, "eval_return_mean": 1.0 + i, "normalized_score": rise * i}
        for i in range(3)
    ]
    append_jsonl(cell.curve_jsonl, curve)
    atomic_write_json(cell.summary_json, {"wall_time_s": 2.0, "mean_env_steps_per_s": 50.0, "iterations": 2})
    return relpath


def _store_with_one_cell(root: Path, suite: str = "fixed", extra: tuple[tuple[str, str, int], ...] = ()) -> ResultStore:
    """One finished dppo+adamw cell on reach, and ``extra`` (algorithm, arm, seed) cells beside it."""
    store = ResultStore(root)
    cells = [("dppo", "adamw", 0), *extra]
    records = [
        {
            "cell_id": f"{i:016d}",
            "relpath": _add_cell(store, suite, algorithm, arm, seed, rise=0.1 + 0.01 * i),
            "algorithm": algorithm,
            "arm": arm,
            "task": "reach",
            "seed": seed,
        }
        for i, (algorithm, arm, seed) in enumerate(cells)
    ]
    store.write_plan(
        suite,
        {
            "suite": suite,
            "baseline": "adamw",
            "arms": sorted({arm for _, arm, _ in cells}, key=lambda a: a != "adamw"),
            "tasks": ["reach"],
            "algorithms": sorted({algorithm for algorithm, _, _ in cells}),
            "metrics": {"reach": "normalized_score"},
            "sweep": None,
            "cells": records,
        },
    )
    return store


@pytest.mark.parametrize(
    "edit",
    [
        lambda plan: plan["cells"][0].update(relpath="../../../../outside"),
        lambda plan: plan["cells"][0].update(relpath="/tmp/outside"),
        lambda plan: plan.update(tasks=["../../../outside"], metrics={"../../../outside": "normalized_score"}),
        lambda plan: plan["cells"][0].update(task="../../x"),
        lambda plan: plan.pop("baseline"),
    ],
)
def test_a_hand_edited_plan_cannot_lead_the_leaderboard_outside(tmp_path: Path, edit, capsys):
    store = _store_with_one_cell(tmp_path / "deep" / "results")
    path = store.plan_json("fixed")
    plan_record = json.loads(path.read_text())
    edit(plan_record)
    path.write_text(json.dumps(plan_record))
    before = _files(tmp_path)
    with pytest.raises(CorruptFile, match="plan.json is corrupt"):
        write_leaderboard(store, "fixed", tmp_path / "deep" / "boards")
    assert _files(tmp_path) == before
    results = str(tmp_path / "deep" / "results")
    assert main(["leaderboard", "--results", results, "--output", str(tmp_path / "deep" / "b")]) == 2
    assert "plan.json is corrupt" in _error_line(capsys)
    assert main(["status", "--results", results]) == 2
    assert "adpo-bench run --suite fixed" in _error_line(capsys)


def test_the_leaderboard_deletes_only_what_it_wrote(tmp_path: Path):
    store = _store_with_one_cell(tmp_path / "results")
    folder = write_leaderboard(store, "fixed", tmp_path / "boards")
    listed = json.loads((folder / MANIFEST).read_text())["files"]
    assert "curves/reach.png" in listed and "scores.csv" in listed and MANIFEST not in listed
    mine = [folder / "notes.md", folder / "mine.csv", folder / "curves" / "mine.png", folder / "study.csv"]
    for path in mine:
        path.write_text("the user's own\n")
    plan_path = store.plan_json("fixed")
    plan_record = json.loads(plan_path.read_text())
    plan_record.update(tasks=["reach", "hopper"], metrics={"reach": "normalized_score", "hopper": "normalized_score"})
    plan_record["cells"][0]["task"] = "hopper"
    plan_path.write_text(json.dumps(plan_record))  # the cell now counts for hopper: reach.png is no longer written
    write_leaderboard(store, "fixed", tmp_path / "boards")
    assert not (folder / "curves" / "reach.png").exists() and (folder / "curves" / "hopper.png").exists()
    assert all(path.read_text() == "the user's own\n" for path in mine)


def test_a_hand_edited_manifest_deletes_nothing_outside(tmp_path: Path):
    store = _store_with_one_cell(tmp_path / "results")
    folder = write_leaderboard(store, "fixed", tmp_path / "boards")
    victim = tmp_path / "victim.md"
    victim.write_text("keep")
    (folder / MANIFEST).write_text(json.dumps({"files": ["../../victim.md", str(victim), "../fixed"]}))
    write_leaderboard(store, "fixed", tmp_path / "boards")
    assert victim.read_text() == "keep"


# --- a run's leaderboard lives beside its store ---------------------------------------------
def test_run_and_leaderboard_write_beside_the_store_not_into_the_working_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "leaderboards" / "tiny").mkdir(parents=True)
    committed = tmp_path / "leaderboards" / "tiny" / "README.md"
    committed.write_text("committed\n")
    results = tmp_path / "elsewhere"
    suite = write_suite(tmp_path / "s", n_iterations=2)
    assert (
        main(
            ["run", "--suite", str(suite), "--optimizer", "adamw", "--seeds", "0", "--results", str(results), "--quiet"]
        )
        == 0
    )
    assert f"leaderboard: {results / 'leaderboards' / 'tiny' / 'README.md'}" in capsys.readouterr().out
    assert committed.read_text() == "committed\n" and len(_files(tmp_path / "leaderboards")) == 1
    readme = results / "leaderboards" / "tiny" / "README.md"
    first = readme.read_bytes()
    readme.unlink()
    assert main(["leaderboard", "--results", str(results)]) == 0
    assert readme.read_bytes() == first
    assert main(["status", "--results", str(results)]) == 0
    assert "tiny: 3 pending, 1 done" in capsys.readouterr().out  # the leaderboards folder is not a suite


# --- timings out of the byte-checked tables; fixed columns ----------------------------------
def test_timings_live_in_their_own_file_and_nothing_else_depends_on_the_machine(tmp_path: Path):
    store = _store_with_one_cell(tmp_path / "results")
    first = write_leaderboard(store, "fixed", tmp_path / "a")
    summary = store.cell_dir("fixed", "reach/dppo/adamw/seed0-000000000000").summary_json
    atomic_write_json(summary, {"wall_time_s": 9.5, "mean_env_steps_per_s": 7.0, "iterations": 2})
    second = write_leaderboard(store, "fixed", tmp_path / "b")
    names = sorted(str(p.relative_to(first)) for p in _files(first))
    assert names == sorted(str(p.relative_to(second)) for p in _files(second))
    differing = [n for n in names if (first / n).read_bytes() != (second / n).read_bytes()]
    assert differing == ["timings.csv"]
    header = (first / "scores.csv").read_text().splitlines()[0]
    assert "wall_time" not in header and "per_s" not in header
    assert "wall_time_s,mean_env_steps_per_s" in (second / "timings.csv").read_text().splitlines()[0]
    assert "9.5,7" in (second / "timings.csv").read_text()


def test_a_no_data_verdict_row_first_keeps_the_columns(tmp_path: Path):
    # dppo (first in the table) has no adapg cell, idql has both: the first verdict row is "no data"
    extra = (("idql", "adamw", 0), ("idql", "adamw", 1), ("idql", "adapg", 0), ("idql", "adapg", 1))
    store = _store_with_one_cell(tmp_path / "results", extra=extra)
    plan_path = store.plan_json("fixed")
    plan_record = json.loads(plan_path.read_text())
    plan_record["cells"].append({**plan_record["cells"][0], "arm": "adapg", "relpath": "not-run-yet"})
    plan_path.write_text(json.dumps(plan_record))
    folder = write_leaderboard(store, "fixed", tmp_path / "boards")
    with open(folder / "verdicts.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["algorithm"], r["label"]) for r in rows] == [("dppo", "no data"), ("idql", "insufficient")]
    assert rows[0]["p_adjusted"] == "" and rows[1]["p_adjusted"] != ""
    assert "_1 planned cell(s) have no finished result yet" in (folder / "README.md").read_text()


# --- divergence is an outcome ---------------------------------------------------------------
HUGE_LR = TINY_SUITE.replace("batch_size = 40", "batch_size = 40\nactor_lr = 1e6")


def test_dppo_at_a_huge_learning_rate_diverges_as_a_recorded_outcome(tmp_path: Path, capsys):
    # Which iteration first turns non-finite, and in which quantity, depends on the CPU's floating-point path
    # (iteration 2 in train_return_mean on one Intel Xeon, 1 in pg_loss on an AMD EPYC): only what follows
    # from the divergence itself is asserted.
    suite = write_suite(tmp_path, n_iterations=4, text=HUGE_LR)
    results, boards = tmp_path / "r", tmp_path / "boards"
    args = ["--suite", str(suite), "--optimizer", "adamw", "--seeds", "0", "--results", str(results), "--quiet"]
    assert main(["run", *args, "--leaderboards", str(boards)]) == 0
    out = capsys.readouterr().out
    assert "ran 1 (1 diverged), failed 0" in out
    (record, cell_dir), *_ = [c for c in ResultStore(results).planned_cells("tiny") if c[0]["arm"] == "adamw"]
    assert cell_dir.status() == DIVERGED
    divergence = cell_dir.divergence()
    at = divergence["iteration"]
    assert 1 <= at <= 4 and divergence["value"] in ("nan", "inf", "-inf")
    assert divergence["last_evaluation"] == max(i for i in (0, 2, 4) if i < at)  # evaluations every 2 iterations
    assert divergence["unevaluated"] == [[i, 320 * i] for i in (2, 4) if i >= at]  # 8 envs x 40 steps each
    assert not cell_dir.checkpoint_pt.exists() and not cell_dir.previous_pt.exists()

    def refuse(constant: str) -> None:
        raise AssertionError(f"a stored number is {constant}")

    for path in (cell_dir.curve_jsonl, cell_dir.iterations_jsonl):  # every stored number is finite JSON
        for line in path.read_text().splitlines() if path.exists() else []:
            json.loads(line, parse_constant=refuse)
    assert [r["iteration"] for r in cell_dir.iterations()] == list(range(1, at))
    assert [r["iteration"] for r in cell_dir.curve()] == [i for i in (0, 2, 4) if i < at]

    assert main(["status", "--results", str(results), "--suite", "tiny"]) == 0
    assert "diverged" in capsys.readouterr().out
    with open(boards / "tiny" / "scores.csv") as fh:
        (row,) = list(csv.DictReader(fh))
    assert row["outcome"] == "diverged" and row["diverged_at"] == str(at)
    assert float(row["final"]) == 0.0  # the last planned evaluation, after the divergence, scores the floor
    assert float(row["pretrained"]) > 0.3
    readme = (boards / "tiny" / "README.md").read_text()
    assert "## Diverged cells" in readme and f"{divergence['quantity']} = {divergence['value']}" in readme

    assert main(["run", *args, "--rerun-failed", "--no-leaderboard"]) == 0
    assert "skipped 1 diverged" in capsys.readouterr().out
    assert main(["run", *args, "--rerun-done", "--no-leaderboard"]) == 0
    assert "ran 1 (1 diverged)" in capsys.readouterr().out
    assert cell_dir.divergence() == divergence  # the same machine diverges the same way again


def test_a_diverged_cell_scores_the_floor_at_every_evaluation_it_never_made(tmp_path: Path):
    store = _store_with_one_cell(tmp_path / "results")
    cell = store.cell_dir("fixed", "reach/dppo/adamw/seed0-000000000000")
    atomic_write_json(cell.cell_json, {"cell": {"config": {"task": {"score_min": -5.0, "score_max": 10.0}}}})
    divergence = {"iteration": 3, "quantity": "loss", "value": "nan", "last_evaluation": 2, "unevaluated": [[4, 400]]}
    cell.mark_diverged(divergence, {"outcome": "diverged"})
    from adpo_bench.report.collect import collect

    (result,) = collect(store, "fixed").cells
    assert result.steps == [0, 100, 200, 400] and result.values == [0.0, 0.1, 0.2, 0.0]
    assert result.returns[-1] == -5.0 and result.final == 0.0
    assert math.isclose(result.auc, (0.05 + 0.15 + 0.2) * 100 / 400)


# --- corrupt files ---------------------------------------------------------------------------
def _flip(path: Path, offset: int = 200) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", ["flip", "truncate"])
def test_a_damaged_checkpoint_falls_back_to_the_previous_one(tmp_path: Path, damage: str):
    cell = CellDir(tmp_path / "cell")
    cell.path.mkdir()
    cell.save_checkpoint({"iteration": 1}, [{"iteration": 0}], [{"iteration": 1}])
    cell.save_checkpoint({"iteration": 2}, [{"iteration": 0}, {"iteration": 2}], [{"iteration": 1}, {"iteration": 2}])
    assert cell.previous_pt.exists()
    if damage == "flip":
        _flip(cell.checkpoint_pt)
    else:
        cell.checkpoint_pt.write_bytes(cell.checkpoint_pt.read_bytes()[:-300])
    said: list[str] = []
    state = cell.load_checkpoint(said.append)
    assert state["iteration"] == 1 and cell.curve() == [{"iteration": 0}]
    assert len(said) == 1 and "checkpoint.pt is corrupt" in said[0] and "checkpoint.pt.prev" in said[0]
    assert not cell.checkpoint_pt.exists()
    _flip(cell.previous_pt)
    said.clear()
    assert cell.load_checkpoint(said.append) is None
    assert len(said) == 1 and "restarting the cell" in said[0]
    assert not cell.previous_pt.exists()


def test_an_unsealed_checkpoint_from_before_checksums_loads_only_when_whole(tmp_path: Path):
    import io

    import torch

    cell = CellDir(tmp_path / "cell")
    cell.path.mkdir()
    buffer = io.BytesIO()
    torch.save({"iteration": 3, "curve": [{"iteration": 0}], "iterations": []}, buffer)
    cell.checkpoint_pt.write_bytes(buffer.getvalue())
    assert cell.load_checkpoint()["iteration"] == 3
    cell.checkpoint_pt.write_bytes(buffer.getvalue()[:-100])
    said: list[str] = []
    assert cell.load_checkpoint(said.append) is None and "torn or truncated" in said[0]


def test_a_cell_resumed_past_a_corrupt_checkpoint_still_matches_an_uninterrupted_run(tmp_path: Path, capsys):
    _, reference = tiny_cell(tmp_path / "ref", n_iterations=6)
    run_cell(reference)
    from adpo_bench.algorithms.dppo import DPPO

    _, cell_dir = tiny_cell(tmp_path / "hurt", n_iterations=6)
    with failing_update(DPPO, 4, "killed"), pytest.raises(FloatingPointError):
        run_cell(cell_dir)  # checkpoints at iterations 2 and 4 → checkpoint.pt (4) and checkpoint.pt.prev (2)
    _flip(cell_dir.checkpoint_pt, offset=len(cell_dir.checkpoint_pt.read_bytes()) // 2)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = cell_dir.path / f".checkpoint.pt.{int(dead.stdout)}.tmp"
    live = cell_dir.path / f".notes.txt.{os.getpid()}.tmp"  # a live writer's
    for path in (stale, live):
        path.write_bytes(b"x" * 10)
    capsys.readouterr()
    summary = run_cell(cell_dir)
    lines = [line for line in capsys.readouterr().err.splitlines() if "corrupt" in line]
    assert len(lines) == 1 and "resuming from checkpoint.pt.prev" in lines[0]
    assert summary["resumes"][0]["iteration"] == 2 and "recovered" in summary["resumes"][0]
    assert without_timing(cell_dir.curve()) == without_timing(reference.curve())
    assert without_timing(cell_dir.iterations()) == without_timing(reference.iterations())
    assert not stale.exists() and live.exists()


def test_stale_temporaries_are_removed_only_when_their_writer_is_gone(tmp_path: Path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    names = [f".summary.json.{int(dead.stdout)}.tmp", f".curve.jsonl.{os.getpid()}.tmp", ".notes.tmp", "a.1.tmp"]
    for name in names:
        (tmp_path / name).write_text("x")
    assert remove_stale_temporaries(tmp_path) == [tmp_path / names[0]]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names[1:])


def test_corrupt_cell_json_and_plan_json_are_one_line_errors(tmp_path: Path, capsys):
    suite = write_suite(tmp_path, n_iterations=2)
    results = tmp_path / "r"
    args = ["--suite", str(suite), "--results", str(results), "--optimizer", "adamw", "--seeds", "0", "--quiet"]
    assert main(["run", *args, "--no-leaderboard"]) == 0
    capsys.readouterr()
    store = ResultStore(results)
    plan_json = store.plan_json("tiny")
    plan_json.write_text('{"suite": "tiny", "cells": [')
    assert main(["status", "--results", str(results)]) == 2
    line = _error_line(capsys)
    assert str(plan_json) in line and "rewrites it" in line
    assert main(["leaderboard", "--results", str(results)]) == 2
    assert str(plan_json) in _error_line(capsys)
    assert main(["run", *args]) == 0  # run rewrites the plan it needs
    assert "skipped 1 done" in capsys.readouterr().out

    (_, cell_dir), *_ = store.planned_cells("tiny")
    done = cell_dir.summary_json.read_bytes()
    cell_dir.cell_json.write_bytes(b"\xff\xfe garbage")
    assert main(["run", *args, "--rerun-done"]) == 2
    line = _error_line(capsys)
    assert str(cell_dir.cell_json) in line and "delete the folder" in line
    assert cell_dir.summary_json.read_bytes() == done  # nothing recorded was lost


def test_a_cell_held_by_another_process_is_running_elsewhere_not_failed(tmp_path: Path, capsys):
    cell, cell_dir = tiny_cell(tmp_path, n_iterations=2, arm="adamw")
    suite = tmp_path / "tiny.toml"
    args = ["--suite", str(suite), "--results", str(tmp_path / "results"), "--optimizer", "adamw", "--seeds", "0"]
    with cell_dir.lock():  # flock conflicts across open file descriptions, even within one process
        assert run_in_process(cell_dir.path).busy
        assert LocalExecutor(workers=2).run_job(Job(cell.label, cell_dir.path)).busy
        assert main(["run", *args, "--quiet", "--no-leaderboard"]) == 0
        out = capsys.readouterr().out
    assert "failed 0, skipped 1 running elsewhere" in out
    assert cell_dir.status() == PENDING and not cell_dir.failed_json.exists()


# --- every input checked when the suite is read ---------------------------------------------
@pytest.mark.parametrize(
    "raw, message",
    [
        (_raw(algorithms={"dppo": {"actor_lr": "abc"}}), "x.toml \\[algorithms.dppo\\]: 'actor_lr' must be float"),
        (_raw(algorithms={"dppo": {"batch_size": True}}), "'batch_size' must be int, got True"),
        (_raw(algorithms={"dppo": {"critic_dims": [256, "x"]}}), "'critic_dims' must be tuple\\[int, ...\\]"),
        (_raw(algorithms={"dppo": {"target_kl": "off"}}), "'target_kl' must be float \\| None"),
        (_raw(algorithms={"dppo": {"actor_lrr": 1e-3}}), "did you mean 'actor_lr'"),
        (_raw(algorithms={"dpo": {"actor_lr": 1e-3}}), "\\[algorithms.dpo\\].*did you mean 'dppo'"),
        (
            _raw(optimizers={"adamw": {}, "adapg": {"lr": "abc"}}),
            "\\[optimizers.adapg\\]: 'lr' is passed by the harness",
        ),
        (
            _raw(optimizers={"adamw": {"lr": 1e-3}, "adapg": {}}),
            "\\[optimizers.adamw\\]: 'lr' is passed by the harness",
        ),
        (_raw(optimizers={"adamw": {}, "adapg": {"omega": "abc"}}), "'omega' of optimizer 'adapg' must be float"),
        (_raw(optimizers={"adamw": {}, "adapg": {"omgea": 1.2}}), "no hyperparameter 'omgea'; did you mean 'omega'"),
        (_raw(optimizers={"adamw": {"weight_decy": 0.0}, "adapg": {}}), "did you mean 'weight_decay'"),
        (_raw(optimizers={"adamw": {"betas": [0.9]}, "adapg": {}}), "'betas' of optimizer 'adamw' must be tuple"),
        (_raw(optimizers={"adamw": {}, "adapg": {"omega": 2.0}}), "adapg' refuses \\{'omega': 2.0\\}.*omega must lie"),
        (_raw(optimizers={"adamw": {}, "adapg": {}, "adapgg": {}}), "\\[optimizers.adapgg\\].*did you mean 'adapg'"),
        (_raw({"seeds": [-1]}), "\\[suite\\]: 'seeds' must be .* non-negative"),
        (_raw({"seeds": [0, 0]}), "'seeds' must be a positive count or a list of distinct"),
        (_raw({"seeds": True}), "'seeds'"),
        (_raw(execution={"workers": 0}), "x.toml \\[execution\\]: 'workers' must be a positive integer"),
        (_raw(execution={"env_workers": 3}), "'env_workers' must be 0"),
        (_raw(overrides=[{"optimizers": {"adapg": {"omega": "abc"}}}]), "overrides\\[0\\] optimizers.adapg: 'omega'"),
        (_raw(overrides=[{"algorithms": {"dppo": {"actor_lr": "x"}}}]), "overrides\\[0\\] algorithms.dppo: 'actor_lr'"),
        (_raw(overrides=[{"algorithm": "dpo", "budget": {"n_iterations": 3}}]), "overrides\\[0\\] algorithm.*'dppo'"),
        (_raw(overrides=[{"budget": {"n_iterations": "3"}}]), "overrides\\[0\\] budget: 'n_iterations' must be"),
        (_raw(sweep={"arm": "adapg", "parameter": "omega", "values": ["abc"]}), "\\[sweep\\].*'omega' of optimizer"),
        (_raw(tasks={"reach": {"checkpoint": "../x"}}), "\\[tasks.reach\\]: checkpoint name '../x'"),
    ],
)
def test_every_input_is_checked_when_the_suite_is_planned(raw, message):
    with pytest.raises(SuiteError, match=message):
        plan(parse_suite(raw, source="x.toml"))


def test_a_bad_value_is_refused_before_any_cell_exists(tmp_path: Path, capsys):
    suite = write_suite(tmp_path)
    suite.write_text(suite.read_text().replace("lam = 0.9", 'lam = 0.9\nomega = "abc"'))
    assert main(["run", "--all", "--suite", str(suite), "--results", str(tmp_path / "r")]) == 2
    line = _error_line(capsys)
    assert f"suite {suite} [optimizers.adapg]: 'omega'" in line
    assert not (tmp_path / "r").exists()


def test_selection_errors_name_the_command_line_flags():
    cells = plan(parse_suite(_raw()))
    with pytest.raises(SuiteError, match="^--seeds \\[5\\] is not in this suite"):
        select(cells, seeds=[5])
    with pytest.raises(SuiteError, match="^--optimizer \\['sgd'\\]"):
        select(cells, arms=["sgd"])


def test_executor_options_are_key_value_pairs_with_typed_values(tmp_path: Path, capsys):
    assert [option_value(v) for v in ("3", "2.5", "true", "False", "slurm", "1e-3")] == [
        3,
        2.5,
        True,
        False,
        "slurm",
        1e-3,
    ]
    from adpo_bench.executors.slurm import SubmititExecutor

    assert executor_options("slurm", SubmititExecutor, ["cluster=debug", "mem_gb=4"]) == {
        "cluster": "debug",
        "mem_gb": 4,
    }
    suite = str(write_suite(tmp_path))
    base = ["run", "--all", "--suite", suite, "--results", str(tmp_path / "r"), "--quiet"]
    assert main([*base, "--executor-option", "foo"]) == 2
    assert "--executor-option 'foo' is not KEY=VALUE" in _error_line(capsys)
    assert main([*base, "--executor-option", "wrkers=2"]) == 2
    assert "local executor takes no such option" in _error_line(capsys)
    assert main([*base, "--executor-option", "workers=2"]) == 2
    assert "set it with --workers" in _error_line(capsys)
    assert not (tmp_path / "r").exists()


@pytest.mark.skipif(bool(__import__("importlib").util.find_spec("ray")), reason="ray is installed")
def test_a_missing_executor_extra_is_a_one_line_error(tmp_path: Path, capsys):
    suite = str(write_suite(tmp_path))
    assert main(["run", "--all", "--suite", suite, "--results", str(tmp_path / "r"), "--executor", "ray"]) == 2
    assert "adpo-bench[ray]" in _error_line(capsys)
