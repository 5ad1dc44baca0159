"""Statistics for comparing optimizers from a few seeds per arm (numpy + scipy only)."""

from adpo_bench.stats._common import Scores
from adpo_bench.stats.aggregate import aggregate_iqm, average_poi, iqm, stratified_bootstrap_ci
from adpo_bench.stats.scores import auc_score, final_score
from adpo_bench.stats.verdict import (
    Label,
    Verdict,
    holm,
    min_achievable_p,
    poi_confidence_interval,
    probability_of_improvement,
    rank_test_pvalues,
    verdict,
    verdict_table,
)

__all__ = [
    "Label",
    "Scores",
    "Verdict",
    "aggregate_iqm",
    "auc_score",
    "average_poi",
    "final_score",
    "holm",
    "iqm",
    "min_achievable_p",
    "poi_confidence_interval",
    "probability_of_improvement",
    "rank_test_pvalues",
    "stratified_bootstrap_ci",
    "verdict",
    "verdict_table",
]
