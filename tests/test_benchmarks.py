"""The benchmark runner works end to end at a check's size (the figures themselves are not asserted:
they depend on the machine)."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_run_all_writes_the_update_and_optimizer_tables(tmp_path: Path):
    env = {**os.environ, "ADPO_BENCH_SCALE": "small"}
    command = [sys.executable, str(ROOT / "benchmarks" / "run_all.py"), "--output", str(tmp_path), "--only"]
    subprocess.run([*command, "update", "optimizers"], check=True, env=env, cwd=ROOT, capture_output=True)
    table = (tmp_path / "benchmarks.md").read_text()
    assert "(scale small, device cpu)" in table
    numbers = r"\| [\d.]+ \| [\d.]+ \| [\d.]+ \| \d+ \|"
    for threads in (1, 2):
        assert re.search(rf"\| {threads} \| minibatches \(whole − before\) {numbers}", table)
    assert re.search(r"\| actor-0\.55M \| adapg-fused-omega1\.0 \| [\d.]+ \| [\d.]+ \|", table)
    assert (tmp_path / "update.json").exists() and (tmp_path / "optimizers.json").exists()


def load_run_all():
    spec = importlib.util.spec_from_file_location("run_all", ROOT / "benchmarks" / "run_all.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_cost_prices_every_locomotion_cell_of_paper_at_the_measured_times(tmp_path: Path):
    run_all = load_run_all()
    with pytest.raises(RuntimeError, match="run the `algorithms` part first"):
        run_all.cost(tmp_path)

    def results(extra_info: dict[str, float], seconds: float) -> str:
        rows = [
            {"params": {"algorithm": "dppo", "arm": arm}, "extra_info": extra_info, "stats": {"median": seconds}}
            for arm in ("adamw", "adapg")
        ]
        return json.dumps({"benchmarks": rows})

    (tmp_path / "algorithms.json").write_text(results({"rollout_s": 20.0, "update_s": 16.0}, 36.5))
    with pytest.raises(RuntimeError, match="run the `evaluations` part first"):
        run_all.cost(tmp_path)
    (tmp_path / "evaluations.json").write_text(results({"episodes": 40, "episode_length_mean": 900}, 36.0))
    table = "\n".join(run_all.cost(tmp_path))
    # 900 training iterations of 36 s and 101 evaluations of 36 s: 10.01 h; 3 tasks x 10 seeds per arm
    assert "| dppo-adamw | 36.0 | 36.0 | 900 + 101 | 10.0 | 30 | 300 |" in table
    assert "| locomotion, all |  |  |  |  | 60 | **601** (13 days, 2 at a time) |" in table
    # with (b)'s env rate, 8,000 steps/s: 80,000 env steps are 10 s of the 36, on 8 cores 1.25 s, and the
    # other 26 s of network work 0.26 s at the assumed speed-up of 100; the evaluations 36 / 8 s each
    env_only = {"name": "test_rollout[env-only]", "extra_info": {"env_steps_per_s": 8000}}
    (tmp_path / "rollout.json").write_text(json.dumps({"benchmarks": [env_only]}))
    table = "\n".join(run_all.cost(tmp_path))
    gpu_h = (900 * (10 / 8 + 26 / 100) + 101 * 36 / 8) / 3600
    assert f"| dppo-adamw | 36.0 | 36.0 | 900 + 101 | 10.0 | 30 | 300 | {gpu_h:.1f} |" in table
    assert f"| **{2 * 30 * gpu_h:.0f}** GPU-node-h |" in table


def test_the_report_keeps_the_latest_table_of_each_part(tmp_path: Path):
    run_all = load_run_all()
    parts = tmp_path / "parts"
    parts.mkdir()
    (parts / "memory.md").write_text("## (f)\n\nold memory table\n")
    (parts / "update.md").write_text("## (c)\n\nupdate table\n")
    run_all.write_report(tmp_path)
    report = (tmp_path / "benchmarks.md").read_text()
    assert report.index("update table") < report.index("old memory table")
    (parts / "memory.md").write_text("## (f)\n\nnew memory table\n")
    run_all.write_report(tmp_path)
    report = (tmp_path / "benchmarks.md").read_text()
    assert "new memory table" in report and "old memory table" not in report and "update table" in report
