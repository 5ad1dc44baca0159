"""TensorBoard: one run per cell, event files in ``<cell>/loggers/tensorboard/``
(``pip install 'adpo-bench[tensorboard]'``).

Each row is flushed as it is logged, so TensorBoard shows a running cell live. A resumed cell opens
its writer with ``purge_step`` at the first iteration it reruns, so TensorBoard hides what the
interrupted run logged past its checkpoint and no step appears twice.
"""

from __future__ import annotations

from typing import Any

from adpo_bench.extras import require
from adpo_bench.loggers import LoggerRun


class TensorBoardLogger:
    def __init__(self, run: LoggerRun) -> None:
        require("tensorboard", "tensorboard", "the tensorboard logger")
        from torch.utils.tensorboard import SummaryWriter

        self._writer = SummaryWriter(str(run.folder), purge_step=run.start_step or None)

    def log(self, prefix: str, row: dict[str, Any], step: int) -> None:
        for key, value in row.items():
            if key != "iteration":
                self._writer.add_scalar(f"{prefix}/{key}", value, step)
        self._writer.flush()  # a row a watcher (and a killed cell's successor) sees at once

    def close(self) -> None:
        self._writer.close()


def tensorboard(run: LoggerRun) -> TensorBoardLogger:
    return TensorBoardLogger(run)
