"""Statistics for comparing optimizers from a few seeds per arm (numpy + scipy only)."""

from adpo_bench.stats._common import Scores
from adpo_bench.stats.aggregate import aggregate_iqm, average_poi, iqm, stratified_bootstrap_ci
from adpo_bench.stats.power import TableDesign, seeds_for_power, simulated_power, table_design
from adpo_bench.stats.scores import auc_score, final_score
from adpo_bench.stats.verdict import (
    CONTROL_TEXT,
    CONTROLS,
    Control,
    Label,
    Verdict,
    adjusted_p,
    min_two_sided_p,
    probability_of_improvement,
    verdict,
    verdict_table,
)

__all__ = [
    "CONTROLS",
    "CONTROL_TEXT",
    "Control",
    "Label",
    "Scores",
    "TableDesign",
    "Verdict",
    "adjusted_p",
    "aggregate_iqm",
    "auc_score",
    "average_poi",
    "final_score",
    "iqm",
    "min_two_sided_p",
    "probability_of_improvement",
    "seeds_for_power",
    "simulated_power",
    "stratified_bootstrap_ci",
    "table_design",
    "verdict",
    "verdict_table",
]
