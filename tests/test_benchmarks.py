"""The benchmark runner works end to end at a check's size (the figures themselves are not asserted:
they depend on the machine)."""

from __future__ import annotations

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
