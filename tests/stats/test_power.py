import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import mannwhitneyu, norm

from adpo_bench.cli import main
from adpo_bench.harness.suite import load_suite
from adpo_bench.report.design import table_designs, undecidable_warning
from adpo_bench.stats import seeds_for_power, simulated_power, table_design
from adpo_bench.stats.power import poi_shift

ROOT = Path(__file__).resolve().parents[2]


def test_the_shift_gives_the_poi_it_is_asked_for() -> None:
    for poi in (0.6, 0.8, 0.9):
        assert norm.cdf(poi_shift(poi) / np.sqrt(2)) == pytest.approx(poi)


def test_one_cell_power_equals_an_independent_simulation_with_scipys_test() -> None:
    rng = np.random.default_rng(9)
    trials, n, shift = 2000, 6, poi_shift(0.85)
    hits = sum(
        mannwhitneyu(rng.normal(size=n) + shift, rng.normal(size=n), alternative="two-sided", method="exact").pvalue
        <= 0.05
        for _ in range(trials)
    )
    ours = simulated_power(n, 1, 0.85, tables=trials, seed=1)
    error = 3 * np.sqrt(2 * 0.25 / trials)  # two independent estimates
    assert ours == pytest.approx(hits / trials, abs=error)


def test_power_grows_with_seeds_and_effect() -> None:
    assert simulated_power(5, 6, 0.8) < simulated_power(10, 6, 0.8) < simulated_power(20, 6, 0.8)
    assert simulated_power(10, 6, 0.7) < simulated_power(10, 6, 0.8) < simulated_power(10, 6, 0.9)
    assert simulated_power(3, 6, 0.99) == 0.0  # 3 v 3 can never reach 0.05 two-sided


def test_seeds_for_power_is_the_first_count_that_reaches_the_target() -> None:
    n = seeds_for_power(6)
    assert n is not None
    assert simulated_power(n, 6, 0.8) >= 0.8 > simulated_power(n - 1, 6, 0.8)
    assert seeds_for_power(6, control="fwer") >= n  # type: ignore[operator]


def test_the_studys_table_at_its_own_seeds_and_at_papers() -> None:
    studys = table_design("adapg", 36, 3)
    assert not studys.decidable and studys.min_adjusted_p == pytest.approx(0.1)
    bonferroni = table_design("adapg", 36, 5, control="fwer")
    assert not bonferroni.decidable and bonferroni.min_adjusted_p == pytest.approx(36 * 2 / 252)
    (paper,) = table_designs(load_suite("paper"))
    assert paper.cells == 36 and paper.seeds == 10 and paper.decidable
    assert simulated_power(10, 36, 0.9, share=20 / 36) >= 0.8  # the study's 20 claimed effects of 36


def test_a_suite_that_cannot_decide_says_so_in_one_line_before_it_runs(tmp_path: Path, capsys) -> None:
    suite = tmp_path / "tiny.toml"
    suite.write_text(
        '[suite]\nname = "tiny"\ntasks = ["reach"]\nalgorithms = ["dppo"]\noptimizers = ["adamw", "adapg"]\n'
        "seeds = 2\n[budget]\nn_iterations = 1\nn_envs = 2\nn_steps = 4\neval_every = 1\nn_eval_envs = 2\n"
    )
    tiny = load_suite(str(suite))
    warning = undecidable_warning(tiny, table_designs(tiny))
    assert warning is not None and "cannot decide any cell" in warning and "\n" not in warning
    demo = load_suite("demo")
    assert undecidable_warning(demo, table_designs(demo)) is None
    assert main(["run", "--suite", str(suite), "--all", "--results", str(tmp_path / "r"), "--quiet"]) == 0
    assert warning in capsys.readouterr().err


def test_power_command_reports_every_table(capsys) -> None:
    assert main(["power", "demo-omega"]) == 0
    out = capsys.readouterr().out
    assert "every omega: 5 cells, 10 v 10 seeds, family-wise error rate" in out
    assert "the chosen value, fresh seeds: 1 cells, 5 v 5 seeds" in out
    assert out.count("0.9 ") >= 2


@pytest.mark.slow
def test_the_calibration_report_runs_and_its_figures_hold(tmp_path: Path) -> None:
    output = tmp_path / "verdicts.md"
    script = ROOT / "benchmarks" / "verdict_calibration.py"
    subprocess.run([sys.executable, str(script), "--output", str(output), "--tables", "4000"], check=True)
    text = output.read_text()
    rates = [float(v) for line in text.splitlines() if line.startswith("| normal") for v in line.split("|")[3:-1]]
    assert rates and max(rates) <= 0.05 + 3 * np.sqrt(0.05 * 0.95 / 4000)
    assert "| 36 | fdr | 0.9 |" in text


def _rows(text: str, start: str) -> list[list[str]]:
    return [[c.strip() for c in line.split("|")[1:-1]] for line in text.splitlines() if line.startswith(start)]


def test_the_readmes_calibration_and_power_figures_are_the_committed_reports() -> None:
    readme = (ROOT / "README.md").read_text()
    report = (ROOT / "docs" / "verdict-calibration.md").read_text()
    assert "--tables 20000" in report
    null = {(r[0], r[1]): r[2:] for r in _rows(report, "| ") if r[1] in ("fdr", "fwer")}
    columns = {"1 cell, 5 v 5": 0, "6 cells, 5 v 5": 1, "6 cells, 10 v 10": 2, "36 cells, 10 v 10": 4}
    shapes = {
        "normal scores, FDR": ("normal", "fdr"),
        "lognormal (skewed), FDR": ("skewed (lognormal, sigma 1.5)", "fdr"),
        "4 distinct values (heavy ties), FDR": ("heavy ties (4 values)", "fdr"),
        "30 % of runs at a diverged floor, FDR": ("30 % at a diverged floor", "fdr"),
        "normal scores, Bonferroni": ("normal", "fwer"),
    }
    (header,) = _rows(readme, "| tables with any verdict when nothing differs")
    for row in _rows(readme, "| "):
        if row[0] in shapes:
            source = null[shapes[row[0]]]
            for name, figure in zip(header[1:], row[1:], strict=True):
                assert figure == f"{float(source[columns[name]]):.3f}", (row[0], name)
    power = {(r[0], r[2]): r[3:] for r in _rows(report, "| ") if r[1] == "fdr" and r[0] in ("6", "36")}
    table = None
    for row in _rows(readme, "| "):
        if row[0].startswith(("6 cells (", "36 cells (")):
            table = row[0].split()[0]
        if table and len(row) == 6 and row[1] in ("0.7", "0.8", "0.9"):
            assert row[2:] == power[(table, row[1])], (table, row[1])
