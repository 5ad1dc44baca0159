"""A stored result names exactly the code and config that made it, and resumes with all its randomness."""

from __future__ import annotations

import io
import json
import os
import random
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from adpo_bench.cli import main
from adpo_bench.harness.run_cell import global_rng_state, seed_global_rngs, set_global_rng_state
from adpo_bench.store.layout import ResultStore
from adpo_bench.store.provenance import git_state_of, is_dirty, math_path

from .helpers import write_suite


def _draws() -> tuple[float, float, float]:
    return float(torch.rand(1)), float(np.random.random()), random.random()


def test_every_global_generator_survives_a_weights_only_checkpoint() -> None:
    seed_global_rngs(7)
    _draws()
    buffer = io.BytesIO()
    torch.save({"torch": torch.get_rng_state(), **global_rng_state()}, buffer)
    expected = [_draws() for _ in range(3)]
    seed_global_rngs(123)  # anything else in between
    _draws()
    saved = torch.load(io.BytesIO(buffer.getvalue()), weights_only=True)
    torch.set_rng_state(saved["torch"])
    set_global_rng_state(saved)
    assert [_draws() for _ in range(3)] == expected


def test_the_harness_seeds_numpys_and_pythons_generators_per_cell() -> None:
    seed_global_rngs(3)
    first = (np.random.random(), random.random())
    seed_global_rngs(3)
    assert (np.random.random(), random.random()) == first


def test_a_hand_edited_config_under_its_old_id_is_refused_before_it_runs(tmp_path: Path, capsys) -> None:
    suite = write_suite(tmp_path, n_iterations=2)
    args = ["run", "--suite", str(suite), "--optimizer", "adamw", "--seeds", "0", "--results", str(tmp_path / "r")]
    assert main([*args, "--quiet", "--no-leaderboard"]) == 0
    ((record, cell_dir),) = [c for c in ResultStore(tmp_path / "r").planned_cells("tiny") if c[0]["arm"] == "adamw"][:1]
    stored = json.loads(cell_dir.cell_json.read_text())
    stored["cell"]["config"]["budget"]["n_iterations"] = 1
    cell_dir.cell_json.write_text(json.dumps(stored))
    capsys.readouterr()
    assert main([*args, "--quiet", "--no-leaderboard", "--rerun-done"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "hashes to cell id" in err[0] and record["cell_id"] in err[0]
    assert cell_dir.summary_json.exists()  # the finished result is not cleared


def _git(root: Path, *args: str) -> None:
    subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True)


def test_provenance_names_a_dirty_checkouts_diff_and_writes_nothing_into_it(tmp_path: Path) -> None:
    _git(tmp_path, "init", "-q")
    (tmp_path / "code.py").write_text("x = 1\n")
    (tmp_path / "other.py").write_text("y = 1\n")
    _git(tmp_path, "add", "code.py", "other.py")
    _git(tmp_path, "-c", "user.email=a@b", "-c", "user.name=a", "commit", "-q", "-m", "one")
    commit, diff = git_state_of(tmp_path)
    assert commit is not None and len(commit) == 40 and diff is None
    (tmp_path / "code.py").write_text("x = 2\n")
    other = tmp_path / "other.py"
    stat = other.stat()
    os.utime(other, ns=(stat.st_atime_ns, stat.st_mtime_ns + 2_000_000_000))  # same content, new stat: a plain
    index = tmp_path / ".git" / "index"  # `git status` would rewrite the index to refresh it
    before = index.read_bytes()
    dirty, digest = git_state_of(tmp_path)
    assert dirty == f"{commit}-dirty" and digest is not None and len(digest) == 64
    (tmp_path / "code.py").write_text("x = 3\n")
    assert git_state_of(tmp_path)[1] != digest  # another diff, another hash
    assert index.read_bytes() == before and not (tmp_path / ".git" / "index.lock").exists()
    assert is_dirty({"git_commit": dirty}) and not is_dirty({"git_commit": commit}) and is_dirty({})


def test_provenance_records_the_cpu_and_the_math_libraries() -> None:
    path = math_path()
    assert path["cpu_model"] and path["torch_cpu_capability"] in {"DEFAULT", "AVX2", "AVX512", "NO AVX", "ZVECTOR"}
    assert path["torch_blas"] and path["numpy_blas"]


@pytest.mark.parametrize("suite", ["demo", "smoke"])
def test_the_leaderboard_check_reports_cells_of_dirty_checkouts(suite: str, tmp_path: Path, capsys) -> None:
    root = Path(__file__).resolve().parents[1]
    assert (
        main(
            [
                "leaderboard",
                "--results",
                str(root / "leaderboards/results"),
                "--suite",
                suite,
                "--output",
                str(tmp_path),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "ran from a checkout with uncommitted changes" in out
    assert "ran from a checkout with uncommitted changes" in (tmp_path / suite / "README.md").read_text()


def test_the_prediction_interval_covers_a_new_seed_at_its_level() -> None:
    from adpo_bench.report.compare import prediction_interval

    rng = np.random.default_rng(0)
    trials = 4000
    hits = 0
    for _ in range(trials):
        committed = list(rng.normal(size=5))
        low, high = prediction_interval(committed)
        hits += low <= rng.normal() <= high
    assert abs(hits / trials - 0.95) <= 3 * np.sqrt(0.95 * 0.05 / trials)


def test_compare_reports_a_rerun_outside_the_committed_seeds_and_a_changed_verdict(tmp_path: Path, capsys) -> None:
    import shutil

    root = Path(__file__).resolve().parents[1]
    rerun = tmp_path / "rerun"
    shutil.copytree(root / "leaderboards/results/smoke", rerun / "smoke")
    assert main(["compare", "--results", str(rerun), "--against", str(root / "leaderboards/results")]) == 0
    assert "60 of 60 rerun cells inside" in capsys.readouterr().out
    for curve in sorted((rerun / "smoke" / "reach" / "qsm" / "adapg").rglob("curve.jsonl")):
        rows = [json.loads(line) for line in curve.read_text().splitlines()]
        for row in rows[1:]:
            row["normalized_score"] += 1.0  # far above every committed seed, on every seed: a verdict moves
        curve.write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert main(["compare", "--results", str(rerun), "--against", str(root / "leaderboards/results")]) == 1
    out = capsys.readouterr().out
    assert "55 of 60 rerun cells inside" in out and "55 reproduced to the bit" in out
    assert (
        "outside: qsm+adapg on reach, seed 0" in out
        and "verdict: qsm+adapg on reach: above here, on par committed" in out
    )
