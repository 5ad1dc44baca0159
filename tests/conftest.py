"""Shared test setup: offline, one torch thread, data and results in temporary folders."""

from __future__ import annotations

import importlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
# checkpoints a user registered on this machine stay out of the tests' registry
os.environ["ADPO_BENCH_CHECKPOINTS"] = tempfile.mkdtemp(prefix="adpo-bench-checkpoints-")

import pytest  # noqa: E402
import torch  # noqa: E402

from adpo_bench import registry  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _one_core(monkeypatch: pytest.MonkeyPatch) -> None:
    """Cells started without --threads get one thread, as the tests' tiny batches run fastest that way
    (tests/test_cpus.py checks the real count)."""
    monkeypatch.setattr("adpo_bench.cpus.available_cores", lambda: 1)


@pytest.fixture(autouse=True)
def _isolated_data(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ADPO_BENCH_DATA", str(tmp_path_factory.getbasetemp() / "datasets"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")


@pytest.fixture
def plugin_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A folder on sys.path for throwaway distributions; the registries forget them afterwards."""
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    yield tmp_path
    for reg in registry.ALL.values():
        reg.refresh()
