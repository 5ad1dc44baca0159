"""benchmarks/bench_reference.py: it skips without the reference, and at a check's size it times both
programs and writes its table (the figures themselves are not asserted: they depend on the machine)."""

from __future__ import annotations

import argparse
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUNNER = ROOT / "benchmarks" / "bench_reference.py"
REFERENCE = Path(os.environ.get("ADPO_REFERENCE_DIR", ROOT.parent / "shared" / "peers" / "dppo-7b10df6"))
REFERENCE_PYTHON = Path(os.environ.get("ADPO_REFERENCE_PYTHON", "/tmp/refenv/bin/python"))
ALGORITHMS = ("dppo", "dipo", "idql", "dql", "qsm", "dawr")


def test_without_the_reference_it_says_it_skips_and_exits_0():
    result = subprocess.run([sys.executable, str(RUNNER)], capture_output=True, text=True, cwd=ROOT, check=False)
    assert result.returncode == 0, result.stderr
    assert "no --reference DIR" in result.stdout and "skipping" in result.stdout


def test_run_all_runs_the_reference_part_only_when_given_the_reference():
    spec = importlib.util.spec_from_file_location("run_all", ROOT / "benchmarks" / "run_all.py")
    run_all = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(run_all)
    without = argparse.Namespace(only=None, reference=None, reference_python=REFERENCE_PYTHON)
    assert "reference" not in run_all.selected_parts(without)
    with_it = argparse.Namespace(only=None, reference=REFERENCE, reference_python=REFERENCE_PYTHON)
    assert list(run_all.selected_parts(with_it))[-1] == "reference"
    with pytest.raises(SystemExit, match="needs --reference"):
        run_all.selected_parts(argparse.Namespace(only=["reference"], reference=None, reference_python=None))


@pytest.mark.slow
def test_small_scale_against_the_reference_times_every_algorithm_in_both_programs(tmp_path: Path):
    if not (REFERENCE / "agent" / "finetune" / "train_ppo_diffusion_agent.py").exists():
        pytest.skip(f"no reference checkout (irom-lab/dppo at 7b10df6) at {REFERENCE} (ADPO_REFERENCE_DIR)")
    if not REFERENCE_PYTHON.exists():
        pytest.skip(f"no reference interpreter at {REFERENCE_PYTHON} (ADPO_REFERENCE_PYTHON; bench_reference.py)")
    command = [sys.executable, str(RUNNER), "--reference", str(REFERENCE), "--python", str(REFERENCE_PYTHON)]
    command += ["--scale", "small", "--threads", "1", "--repeats", "1", "--warmup", "1"]
    command += ["--output", str(tmp_path / "t.md")]
    subprocess.run(command, check=True, cwd=ROOT, capture_output=True, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    table = (tmp_path / "t.md").read_text()
    numbers = r"[\d.]+ \([\d.]+–[\d.]+\) \| [\d.]+ \([\d.]+–[\d.]+\) \| [\d.]+ \| [\d.]+× \|"
    for algorithm in ALGORITHMS:
        assert re.search(rf"\| {algorithm} \| \*\*iteration\*\* \| {numbers}", table), algorithm
    for phase in ("sampling", "env stepping", "no-grad pass and GAE", "PPO epochs"):
        assert re.search(rf"\| dppo \| {phase} \| {numbers}", table), phase
    assert re.search(r"^CPU: .+\(\d+ CPUs\)\.$", table, re.MULTILINE)
    for side in ("Reference", "Project"):
        assert re.search(rf"^{side}: torch .+ CPU capability \w+, 1 torch threads, .*BLAS_INFO=", table, re.MULTILINE)


def test_the_table_gives_medians_their_spread_and_both_ratios():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import bench_reference
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    reference = SimpleNamespace(results=[{"rollout_s": s, "iteration_s": 2 * s} for s in (3.0, 4.0, 9.0)])
    project = SimpleNamespace(results=[{"rollout_s": s, "iteration_s": 2 * s} for s in (1.0, 2.0, 2.5)])
    rows = bench_reference.table({"dipo": (reference, project)})
    assert rows[2] == "| dipo | rollout | 4.00 (3.00–9.00) | 2.00 (1.00–2.50) | 0.50 | 2.00× |"
    assert rows[3] == "| dipo | **iteration** | 8.00 (6.00–18.00) | 4.00 (2.00–5.00) | 0.50 | 2.00× |"
    assert len(rows) == 4  # phases neither program timed are left out
