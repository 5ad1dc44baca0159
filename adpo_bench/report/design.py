"""What a suite's verdict tables can decide, said before any cell runs (``adpo-bench power``, ``run``).

A suite's families are the ones its leaderboard will use (report/tables.py): one per candidate
arm's table, or for a sweep one Bonferroni family over every swept value, and, where the sweep
names its selection seeds, one family for the chosen values on the fresh seeds.
"""

from __future__ import annotations

from adpo_bench.harness.suite import Suite
from adpo_bench.stats import TableDesign, simulated_power, table_design

POWER_SEEDS = (3, 5, 10, 20)
POWER_POIS = (0.7, 0.8, 0.9)


def table_designs(suite: Suite) -> list[TableDesign]:
    cells = len(suite.tasks) * len(suite.algorithms)
    seeds = len(suite.seeds)
    alpha, control = float(suite.verdicts["alpha"]), suite.verdicts["control"]
    candidates = [a for a in suite.arms if a != suite.baseline]
    if suite.sweep is None:
        return [table_design(arm, cells, seeds, alpha=alpha, control=control) for arm in candidates]
    designs = [
        table_design(f"every {suite.sweep['parameter']}", cells * len(candidates), seeds, alpha=alpha, control="fwer")
    ]
    if "select_seeds" in suite.sweep:
        fresh = seeds - len(suite.sweep["select_seeds"])
        designs.append(table_design("the chosen value, fresh seeds", cells, fresh, alpha=alpha, control=control))
    return designs


def design_lines(designs: list[TableDesign]) -> list[str]:
    return [f"verdicts, {d.line()}" for d in designs]


def undecidable_warning(suite: Suite, designs: list[TableDesign]) -> str | None:
    """One line when a table of the suite (``designs``, :func:`table_designs`) can decide no cell (its curves
    are still worth running)."""
    blocked = [d for d in designs if not d.decidable]
    if not blocked:
        return None
    names = ", ".join(d.arm for d in blocked)
    return (
        f"warning: suite {suite.name!r}: with {blocked[0].seeds} seeds per arm the verdict table(s) of {names} cannot "
        f"decide any cell (smallest adjusted p {blocked[0].min_adjusted_p:.3g} > {blocked[0].alpha:g}); `adpo-bench "
        f"power {suite.name}` says how many seeds would"
    )


def power_report(suite: Suite) -> str:
    """Each table's design line, then its simulated power for a few seed counts and effect sizes."""
    lines = [f"{suite.name}:"]
    for design in table_designs(suite):
        lines.append(f"  {design.line()}")
        counts = sorted({*POWER_SEEDS, design.seeds})
        lines.append("    power per effect cell (half the table's cells with the effect), seeds per arm:")
        lines.append("      PoI  " + "".join(f"{n:>7}" for n in counts))
        for poi in POWER_POIS:
            row = [
                simulated_power(n, design.cells, poi, alpha=design.alpha, control=design.control) if n >= 2 else 0.0
                for n in counts
            ]
            lines.append(f"      {poi:<4} " + "".join(f"{p:>7.2f}" for p in row))
    return "\n".join(lines)
