"""Executors on a cluster's terms: SLURM requeue resumes a cell that hits its time limit, Ray reruns a cell
whose worker dies, per-cell resources come from the suite, and no executor runs a cell another process holds."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from adpo_bench import registry
from adpo_bench.cli import main
from adpo_bench.executors.base import Job, Outcome
from adpo_bench.executors.local import LocalExecutor
from adpo_bench.executors.slurm import ResumableCell, SubmititExecutor
from adpo_bench.harness.plan import plan
from adpo_bench.harness.run_cell import prepare_cell, run_cell
from adpo_bench.harness.suite import SuiteError, load_suite
from adpo_bench.store.layout import DONE, CellDir, ResultStore

from .helpers import make_distribution, tiny_cell, without_timing

HAS_RAY = importlib.util.find_spec("ray") is not None

# An algorithm plugin for cells in other processes: DPPO that sleeps SLOW_DPPO_SECONDS per update, and,
# armed by a file `arm-kill` beside it or by SLOW_DPPO_KILL=1, kills its own process once at its third
# update (leaving `killed-once`).
PLUGIN = """
import os, signal, time
from pathlib import Path
from adpo_bench.algorithms.dppo import DPPO

HERE = Path(__file__).parent

class SlowDPPO(DPPO):
    name = "slow-dppo"

    def update(self, iteration):
        time.sleep(float(os.environ.get("SLOW_DPPO_SECONDS", "0")))
        armed = (HERE / "arm-kill").exists() or os.environ.get("SLOW_DPPO_KILL") == "1"
        if iteration == 2 and armed and not (HERE / "killed-once").exists():
            (HERE / "killed-once").write_text(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)
        return super().update(iteration)
"""

SUITE = """
[suite]
name = "exec"
tasks = ["reach"]
algorithms = ["slow-dppo"]
optimizers = ["adamw"]
seeds = [0]

[budget]
n_iterations = {n_iterations}
n_envs = 4
n_steps = 5
eval_every = 2
n_eval_envs = 4

[execution]
checkpoint_every = 1
{execution}

[optimizers.adamw]
weight_decay = 0.0

[algorithms.slow-dppo]
batch_size = 20
update_epochs = 1
"""


def _install_plugin(root: Path) -> None:
    make_distribution(root, "slow-algo", {"adpo_bench.algorithms": {"slow-dppo": "slow_algo_plugin:SlowDPPO"}}, PLUGIN)
    importlib.invalidate_caches()
    registry.algorithms.refresh()


def _cell(folder: Path, n_iterations: int, execution: str = "") -> tuple[Job, CellDir]:
    path = folder / "suite.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(SUITE.format(n_iterations=n_iterations, execution=execution))
    (cell,) = plan(load_suite(str(path)))
    cell_dir = ResultStore(folder / "results").cell_dir("exec", cell.relpath)
    prepare_cell(cell_dir, cell)
    return Job(cell.label, cell_dir.path), cell_dir


@pytest.fixture
def plugin(plugin_root: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The plugin on sys.path here and on PYTHONPATH for the processes executors start."""
    _install_plugin(plugin_root)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(plugin_root), os.environ.get("PYTHONPATH", "")]))
    return plugin_root


def _uninterrupted(folder: Path, n_iterations: int) -> CellDir:
    _, cell_dir = _cell(folder, n_iterations)
    run_cell(cell_dir)
    return cell_dir


def _same_run(a: CellDir, b: CellDir) -> None:
    assert a.status() == b.status() == DONE
    assert without_timing(a.curve()) == without_timing(b.curve())
    assert without_timing(a.iterations()) == without_timing(b.iterations())


# --- SLURM (submitit) ----------------------------------------------------------------------
def test_cells_are_submitted_as_checkpointable_jobs_that_resubmit_themselves():
    job = ResumableCell("/somewhere/cell", 2)
    again = job.checkpoint()
    assert isinstance(again.function, ResumableCell) and again.function.path == "/somewhere/cell"
    assert again.function.threads == 2 and not again.args and not again.kwargs


@pytest.mark.slow
def test_slurm_cell_that_hits_its_time_limit_is_requeued_and_completes_with_the_uninterrupted_curve(
    plugin: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    """submitit's local cluster signals a job 30 s before its limit: a 45 s limit leaves each attempt 15 s,
    less than the cell's 6 × 2.5 s of updates, so it must be requeued (at least once) to finish."""
    reference = _uninterrupted(tmp_path / "reference", 6)
    monkeypatch.setenv("SLOW_DPPO_SECONDS", "2.5")
    job, cell_dir = _cell(tmp_path / "cluster", 6)
    executor = SubmititExecutor(
        workers=1, threads=1, folder=tmp_path / "submitit", cluster="local", local_timeout_min=0.75
    )
    outcomes: list[Outcome] = []
    executor.run([job], lambda j, o: outcomes.append(o))
    assert outcomes == [Outcome(True)]
    resumes = (cell_dir.summary() or {})["resumes"]
    assert resumes and all(r["exact"] for r in resumes) and 0 < resumes[0]["iteration"] < 6
    assert not cell_dir.failed_json.exists()
    _same_run(cell_dir, reference)


def test_slurm_resources_come_from_the_suite_and_fractional_gpus_are_refused(plugin: Path, tmp_path: Path):
    executor = SubmititExecutor(workers=1, threads=1, folder=tmp_path / "submitit", cluster="debug")
    job, _ = _cell(tmp_path / "a", 2, "cpus_per_cell = 3\ngpus_per_cell = 1")
    assert executor._resources(job) == (3, 1)
    job, _ = _cell(tmp_path / "b", 2, "gpus_per_cell = 0.5")
    outcomes: list[Outcome] = []
    executor.run([job], lambda j, o: outcomes.append(o))
    assert outcomes == [
        Outcome(False, "gpus_per_cell = 0.5: a SLURM job gets whole GPUs (the ray executor shares them)")
    ]


def test_execution_resources_are_checked_when_the_suite_is_read(plugin: Path, tmp_path: Path):
    with pytest.raises(SuiteError, match="'gpus_per_cell' must be a number >= 0"):
        _cell(tmp_path, 2, "gpus_per_cell = -1")
    with pytest.raises(SuiteError, match="'cpus_per_cell' must be a positive integer"):
        _cell(tmp_path, 2, "cpus_per_cell = 0.5")


# --- local worker processes ----------------------------------------------------------------
def test_local_workers_see_the_environment_of_each_run_and_a_killed_cell_resumes_to_the_same_curve(
    plugin: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    """The worker processes fork from a server started with the first run; a variable set after it must
    still reach the next cell (here it arms the plugin's kill), and the killed cell, run again, resumes
    from its checkpoint to the curve of a cell that was never interrupted."""
    executor = LocalExecutor(workers=2, threads=1)
    outcomes: list[Outcome] = []
    reference_job, reference = _cell(tmp_path / "reference", 4)
    executor.run([reference_job], lambda j, o: outcomes.append(o))
    monkeypatch.setenv("SLOW_DPPO_KILL", "1")
    job, cell_dir = _cell(tmp_path / "killed", 4)
    executor.run([job], lambda j, o: outcomes.append(o))
    executor.run([job], lambda j, o: outcomes.append(o))
    assert outcomes[0] == outcomes[2] == Outcome(True)
    assert outcomes[1].error == f"killed by signal 9; see {job.path / 'run.log'}"
    assert (plugin / "killed-once").exists()
    assert [r["iteration"] for r in (cell_dir.summary() or {})["resumes"]] == [2]
    _same_run(cell_dir, reference)
    assert "done: final return" in (cell_dir.path / "run.log").read_text()


@pytest.mark.skipif(sys.platform == "win32", reason="process groups and SIGINT are POSIX")
def test_ctrl_c_stops_a_local_run_without_starting_the_cells_still_queued(plugin: Path, tmp_path: Path):
    """SIGINT to the terminal's process group, as Ctrl-C sends it, while 2 workers run the first 2 of 4
    cells: the command exits with 130, the 2 queued cells never start, and a second run finishes all 4."""
    suite = tmp_path / "suite.toml"
    suite.write_text(SUITE.format(n_iterations=4, execution="").replace("seeds = [0]", "seeds = [0, 1, 2, 3]"))
    results = tmp_path / "results"
    command = [sys.executable, "-m", "adpo_bench", "run", "--all", "--suite", str(suite), "--results", str(results)]
    command += ["--workers", "2", "--threads", "1", "--quiet", "--no-leaderboard"]
    env = {**os.environ, "SLOW_DPPO_SECONDS": "1"}
    proc = subprocess.Popen(command, env=env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(results.rglob("iterations.jsonl"))) < 2 and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()[0]
    os.killpg(proc.pid, signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    cells = [cell_dir for _, cell_dir in ResultStore(results).planned_cells("exec")]
    assert sorted(c.status() for c in cells) == ["partial", "partial", "pending", "pending"], out
    assert not any(c.failed_json.exists() for c in cells)
    assert main(["run", "--all", "--suite", str(suite), "--results", str(results), "--quiet", "--no-leaderboard"]) == 0
    assert all(c.status() == DONE for c in cells)


# --- the cell lock, on every executor ------------------------------------------------------
@pytest.mark.parametrize(
    "make",
    [
        pytest.param(lambda tmp: LocalExecutor(1), id="local-in-process"),
        pytest.param(lambda tmp: LocalExecutor(2), id="local-worker-processes"),
        pytest.param(lambda tmp: SubmititExecutor(1, 1, folder=tmp / "s", cluster="debug"), id="submitit-debug"),
        pytest.param(lambda tmp: SubmititExecutor(1, 1, folder=tmp / "s", cluster="local"), id="submitit-local"),
    ],
)
def test_no_executor_runs_a_cell_another_process_holds(tmp_path: Path, make: Any):
    _, cell_dir = tiny_cell(tmp_path, n_iterations=2)
    outcomes: list[Outcome] = []
    with cell_dir.lock():  # as another `adpo-bench run` holding the cell would
        make(tmp_path).run([Job("held", cell_dir.path)], lambda j, o: outcomes.append(o))
    assert len(outcomes) == 1 and outcomes[0].busy and not outcomes[0].ok
    assert cell_dir.status() == "pending" and not cell_dir.failed_json.exists()


# --- Ray -----------------------------------------------------------------------------------
needs_ray = pytest.mark.skipif(not HAS_RAY, reason="ray is not installed (pip install 'adpo-bench[ray]')")


@needs_ray
def test_ray_joins_the_given_address_and_sizes_a_local_instance_otherwise(monkeypatch: pytest.MonkeyPatch):
    import ray

    from adpo_bench.executors.ray import RayExecutor

    calls: list[dict[str, Any]] = []
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", lambda **kwargs: calls.append(kwargs))
    RayExecutor(workers=3, threads=2, address="ray://head:10001")
    RayExecutor(workers=3, threads=2)
    assert calls[0]["address"] == "ray://head:10001" and "num_cpus" not in calls[0]
    assert calls[1]["address"] is None and calls[1]["num_cpus"] == 6


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory: pytest.TempPathFactory):
    """One local Ray instance for this module's tests (starting one takes seconds), with 2 CPUs and one
    (declared) GPU, its workers seeing the test plugin through PYTHONPATH."""
    import ray

    root = tmp_path_factory.mktemp("ray-plugin")
    _install_plugin(root)
    saved = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(root), saved or ""])
    sys.path.insert(0, str(root))
    registry.algorithms.refresh()
    ray.init(num_cpus=2, num_gpus=1, include_dashboard=False, log_to_driver=False)
    yield root
    ray.shutdown()
    sys.path.remove(str(root))
    if saved is None:
        os.environ.pop("PYTHONPATH", None)
    else:
        os.environ["PYTHONPATH"] = saved
    registry.algorithms.refresh()


@needs_ray
@pytest.mark.slow
def test_ray_cell_whose_worker_dies_is_rerun_and_resumes_from_its_checkpoint(ray_cluster: Path, tmp_path: Path):
    from adpo_bench.executors.ray import RayExecutor

    reference = _uninterrupted(tmp_path / "reference", 4)
    (ray_cluster / "arm-kill").write_text("")
    try:
        job, cell_dir = _cell(tmp_path / "cluster", 4)
        outcomes: list[Outcome] = []
        executor = RayExecutor(workers=1, threads=1)
        executor.run([job], lambda j, o: outcomes.append(o))
    finally:
        (ray_cluster / "arm-kill").unlink()
    assert (ray_cluster / "killed-once").exists()  # its first worker did die, at its third update
    assert outcomes == [Outcome(True)]
    resumes = (cell_dir.summary() or {})["resumes"]
    assert [r["iteration"] for r in resumes] == [2] and resumes[0]["exact"]
    _same_run(cell_dir, reference)


@needs_ray
@pytest.mark.slow
def test_ray_takes_per_cell_resources_from_the_suite_and_respects_the_cell_lock(ray_cluster: Path, tmp_path: Path):
    from adpo_bench.executors.ray import RayExecutor

    executor = RayExecutor(workers=1, threads=1, max_retries=0)
    shared, _ = _cell(tmp_path / "a", 2, "gpus_per_cell = 0.5")
    assert executor.resources(shared) == {"num_cpus": 1.0, "num_gpus": 0.5}
    job, cell_dir = _cell(tmp_path / "b", 2, "cpus_per_cell = 2\ngpus_per_cell = 0.25")
    assert executor.resources(job) == {"num_cpus": 2.0, "num_gpus": 0.25}
    outcomes: list[Outcome] = []
    with cell_dir.lock():
        executor.run([job], lambda j, o: outcomes.append(o))
    assert len(outcomes) == 1 and outcomes[0].busy
    executor.run([job, shared], lambda j, o: outcomes.append(o))  # both fit at once: 0.25 + 0.5 of the one GPU
    assert outcomes[1:] == [Outcome(True), Outcome(True)] and cell_dir.status() == DONE


def test_a_cell_told_to_exit_mid_run_is_partial_not_failed(tmp_path: Path):
    """submitit requeues by raising SystemExit inside the running cell: that must leave it resumable, not failed."""
    from adpo_bench.algorithms.dppo import DPPO

    _, cell_dir = tiny_cell(tmp_path, n_iterations=4)
    original = DPPO.update

    def exit_at_third(self: Any, iteration: int) -> dict[str, float]:
        if iteration == 2:
            raise SystemExit(3)
        return original(self, iteration)

    DPPO.update = exit_at_third  # type: ignore[method-assign]
    try:
        with pytest.raises(SystemExit):
            run_cell(cell_dir)
    finally:
        DPPO.update = original  # type: ignore[method-assign]
    assert cell_dir.status() == "partial" and not cell_dir.failed_json.exists()
    run_cell(cell_dir)
    assert cell_dir.status() == DONE and [r["iteration"] for r in (cell_dir.summary() or {})["resumes"]] == [2]
