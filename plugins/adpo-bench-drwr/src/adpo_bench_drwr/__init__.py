"""DRWR, the DPPO reference's reward-weighted regression for diffusion policies, as an adpo_bench algorithm plugin."""

from __future__ import annotations

from adpo_bench_drwr.drwr import DRWR, DRWRConfig, episode_returns

__all__ = ["DRWR", "DRWRConfig", "episode_returns"]
