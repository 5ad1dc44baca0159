"""Cells on a CUDA device: every algorithm runs, keeps its tensors on the device through rollout and
update, and resumes exactly. The CUDA cases are skipped where there is no GPU; two CPU cases check
the test itself."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import torch

from adpo_bench import registry
from adpo_bench.harness.run_cell import CellRunner, run_cell
from adpo_bench.store.layout import DONE, FAILED

from .helpers import algorithm_suite, failing_update, tiny_cell, without_timing

OFF_POLICY = "batch_size = 32\nreplay_ratio = 1\nn_critic_warmup_itr = 1\ncritic_dims = [32, 32, 32]"
PARAMS = {
    "dppo": "batch_size = 40\nupdate_epochs = 2\nreward_scale_running = true",
    "dipo": OFF_POLICY,
    "idql": OFF_POLICY + "\nnum_sample = 3",
    "dql": OFF_POLICY,
    "qsm": OFF_POLICY,
    "dawr": "batch_size = 32\nreplay_ratio = 1\nn_critic_warmup_itr = 1",
}
needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
CASES = [pytest.param("cuda", name, marks=needs_cuda, id=f"cuda-{name}") for name in PARAMS] + [
    pytest.param("cpu", name, id=f"cpu-{name}") for name in ("dppo", "idql")
]


def device_suite(algorithm: str, device: str) -> str:
    text = algorithm_suite(algorithm, PARAMS[algorithm])
    return text.replace("[budget]", f'[execution]\ndevice = "{device}"\n\n[budget]')


def tensors(obj: Any, where: str = "") -> list[tuple[str, torch.Tensor]]:
    """Every tensor reachable through dicts, lists and an object's attributes, with where it is."""
    if isinstance(obj, torch.Tensor):
        return [(where, obj)]
    if isinstance(obj, dict):
        return [t for k, v in obj.items() for t in tensors(v, f"{where}.{k}")]
    if isinstance(obj, list | tuple):
        return [t for i, v in enumerate(obj) for t in tensors(v, f"{where}[{i}]")]
    return []


@pytest.mark.parametrize(("device", "algorithm"), CASES)
def test_a_cell_keeps_its_tensors_on_the_device_and_resumes_exactly(tmp_path: Path, device: str, algorithm: str):
    text = device_suite(algorithm, device)
    cell, reference = tiny_cell(tmp_path / "ref", 4, "adapg", text=text)
    runner = CellRunner(cell, reference)
    try:
        runner.run()
        state = runner.algo.state_dict()
        held = [(n, t) for n, t in tensors(state) if not n.endswith(".step")]  # optimizers keep step counts on the CPU
        for name, value in vars(runner.algo).items():
            if hasattr(value, "state_dict") and not isinstance(value, torch.nn.Module | torch.optim.Optimizer):
                held += tensors(value.state_dict(), name)
    finally:
        runner.close()
    assert reference.status() == DONE
    assert held and all(t.device.type == device for _, t in held), [n for n, t in held if t.device.type != device]

    _, resumed = tiny_cell(tmp_path / "resumed", 4, "adapg", text=text)
    with failing_update(registry.algorithms.get(algorithm), 2), pytest.raises(FloatingPointError):
        run_cell(resumed)
    assert resumed.status() == FAILED
    run_cell(resumed)
    assert without_timing(resumed.curve()) == without_timing(reference.curve())
    assert without_timing(resumed.iterations()) == without_timing(reference.iterations())
