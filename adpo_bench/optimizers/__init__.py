"""Optimizers: ADAPG and the AdamW baseline, registered as ``adapg`` and ``adamw``."""

from adpo_bench.optimizers.adamw import adamw
from adpo_bench.optimizers.adapg import ADAPG

__all__ = ["ADAPG", "adamw"]
