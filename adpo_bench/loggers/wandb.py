"""Weights & Biases: one run per cell, named after it, its resolved config as the run's config
(``pip install 'adpo-bench[wandb]'``). Offline unless ``WANDB_MODE`` says otherwise; its files lie in
``<cell>/loggers/wandb/``. The run's id is the cell's, so a resumed cell continues its run, and it
logs each step once: a resumed cell starts after its checkpoint's iteration.
"""

from __future__ import annotations

import os
from typing import Any

from adpo_bench.extras import require
from adpo_bench.loggers import LoggerRun

PROJECT = "adpo-bench"


class WandbLogger:
    def __init__(self, run: LoggerRun) -> None:
        require("wandb", "wandb", "the wandb logger")
        import wandb

        self._run = wandb.init(
            project=os.environ.get("WANDB_PROJECT", PROJECT),
            name=run.name,
            id=run.cell_id,
            config=run.config,
            dir=str(run.folder),
            mode=os.environ.get("WANDB_MODE", "offline"),  # type: ignore[arg-type]
            resume="allow",
            reinit="create_new",
        )

    def log(self, prefix: str, row: dict[str, Any], step: int) -> None:
        self._run.log({f"{prefix}/{k}": v for k, v in row.items() if k != "iteration"}, step=step)

    def close(self) -> None:
        self._run.finish()


def wandb(run: LoggerRun) -> WandbLogger:
    return WandbLogger(run)
