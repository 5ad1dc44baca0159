"""One entry point for demonstrations, whatever their format: Minari data sets and robomimic HDF5 files.

``robomimic/<task>/<name>`` ids and paths of ``.hdf5`` files are read by
:mod:`adpo_bench.datasets.robomimic_io`; every other id is a Minari data set
(:mod:`adpo_bench.datasets.minari_io`), local or, with ``download=True``, from Minari's remote.
"""

from __future__ import annotations

from pathlib import Path

from adpo_bench.datasets import minari_io, robomimic_io
from adpo_bench.datasets.minari_io import Transitions


def load_demonstrations(
    source: str, *, root: str | Path | None = None, download: bool = False, verify: bool = True
) -> Transitions:
    if robomimic_io.is_robomimic_source(source):
        return robomimic_io.load_robomimic(source, root=root, verify=verify)
    return minari_io.load_transitions(source, root=root, download=download, verify=verify)
