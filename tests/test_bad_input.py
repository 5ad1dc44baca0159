"""Bad input is a one-line error before anything runs: values out of range, a device this machine lacks,
files where folders must be, a suite that is not UTF-8, a mistyped executor option, a lying checkpoint."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from adpo_bench import registry
from adpo_bench.checkpoints import local
from adpo_bench.cli import main
from adpo_bench.fileio import file_sha256

from .helpers import TINY_SUITE, write_suite


def _error_line(capsys: pytest.CaptureFixture[str]) -> str:
    # a `warning: ...` line (a suite too small to decide, say) may come before the error
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith("warning: ")]
    assert len(err) == 1, err
    assert err[0].startswith("adpo-bench: error: ")
    return err[0]


def _run(tmp_path: Path, text: str, *extra: str) -> int:
    suite = write_suite(tmp_path / "work", n_iterations=2, text=text)
    args = ["run", "--suite", str(suite), "--optimizer", "adamw", "--seeds", "0", "--quiet", "--no-leaderboard"]
    return main([*args, "--results", str(tmp_path / "r"), *extra])


ALGORITHM = "[algorithms.dppo]\nbatch_size = 40\nupdate_epochs = 2\n"


@pytest.mark.parametrize(
    "old, new, message",
    [
        (ALGORITHM, ALGORITHM + "actor_lr = nan\n", "'actor_lr' must be a finite number, got nan"),
        (ALGORITHM, ALGORITHM + "actor_lr = inf\n", "'actor_lr' must be a finite number, got inf"),
        (ALGORITHM, ALGORITHM + "actor_lr = -1.0\n", "'actor_lr' must be > 0, got -1.0"),
        (ALGORITHM, ALGORITHM + "critic_lr = 0.0\n", "'critic_lr' must be > 0, got 0.0"),
        ("batch_size = 40", "batch_size = 0", "'batch_size' must be >= 1 and <= 1e+08, got 0"),
        ("batch_size = 40", "batch_size = -5", "'batch_size' must be >= 1 and <= 1e+08, got -5"),
        ("update_epochs = 2", "update_epochs = 100000000000000000000", "'update_epochs' must be >= 1 and <= 10000"),
        ("n_iterations = 2", "n_iterations = 9223372036854775807", "'n_iterations' must be a positive integer up to"),
        ("n_envs = 8", "n_envs = 1000000000000", "'n_envs' must be a positive integer up to 10,000, got 1000000000000"),
        ("[budget]", '[execution]\ndevice = "banana"\n\n[budget]', "'device' 'banana' is not a torch device name"),
        ("[budget]", '[execution]\ndevice = "cuda:7"\n\n[budget]', "'device' 'cuda:7' is not on this machine"),
        ("[budget]", "[execution]\ngpus_per_cell = nan\n\n[budget]", "'gpus_per_cell' must be a number >= 0 and <= 64"),
        ("lam = 0.9", "lam = nan", "'lam' of optimizer 'adapg' must be a finite number, got nan"),
    ],
    ids=lambda v: v if isinstance(v, str) and len(v) < 30 else None,
)
def test_a_value_out_of_its_range_is_refused_before_any_cell_exists(tmp_path: Path, capsys, old, new, message):
    text = TINY_SUITE.replace("n_iterations = {n_iterations}", "n_iterations = 2")
    assert old in text
    assert _run(tmp_path, text.replace(old, new)) == 2
    assert message in _error_line(capsys)
    assert not (tmp_path / "r").exists()


def test_every_builtin_suites_values_are_within_their_ranges():
    from adpo_bench.harness.plan import plan
    from adpo_bench.harness.suite import builtin_suites, load_suite

    for name in sorted(builtin_suites()):
        suite = load_suite(name)
        if all(registry.tasks.get(task).missing() is None for task in suite.tasks):
            try:
                assert plan(suite)
            except Exception as exc:  # a checkpoint that does not ship is another matter
                assert "checkpoint" in str(exc), (name, exc)


def test_a_suite_file_that_is_not_utf8_is_one_line(tmp_path: Path, capsys):
    suite = write_suite(tmp_path, n_iterations=2)
    suite.write_bytes(suite.read_bytes().replace(b'name = "tiny"', b'name = "tiny" # caf\xe9'))
    assert main(["run", "--all", "--suite", str(suite), "--results", str(tmp_path / "r"), "--quiet"]) == 2
    assert f"suite file {suite} is not UTF-8 text" in _error_line(capsys)


def test_a_mistyped_executor_option_is_refused(tmp_path: Path, capsys):
    text = TINY_SUITE.replace("n_iterations = {n_iterations}", "n_iterations = 2")
    assert _run(tmp_path, text, "--executor-option", "fork_server=banana") == 2
    assert "--executor-option fork_server: must be bool, got 'banana'" in _error_line(capsys)
    assert not (tmp_path / "r").exists()


def test_a_file_where_a_folder_must_be_is_one_line(tmp_path: Path, capsys):
    file = tmp_path / "FILE"
    file.write_text("mine\n")
    text = TINY_SUITE.replace("n_iterations = {n_iterations}", "n_iterations = 2")
    suite = write_suite(tmp_path / "work", n_iterations=2, text=text)
    args = ["run", "--suite", str(suite), "--optimizer", "adamw", "--seeds", "0", "--quiet"]
    assert main([*args, "--results", str(tmp_path / "r"), "--leaderboards", str(file / "boards")]) == 2
    assert f"leaderboard folder {file / 'boards'}: {file} is a file" in _error_line(capsys)
    assert not (tmp_path / "r").exists()  # refused before any cell ran
    assert main([*args, "--results", str(tmp_path / "r"), "--no-leaderboard"]) == 0
    capsys.readouterr()
    assert main(["leaderboard", "--results", str(tmp_path / "r"), "--output", str(file)]) == 2
    assert f"leaderboard folder {file}: {file} is a file, not a folder" in _error_line(capsys)
    assert main(["status", "--results", str(file)]) == 2
    assert f"{file}: a file stands where a folder is needed" in _error_line(capsys)
    assert file.read_text() == "mine\n"


# --- local checkpoints whose header lies ------------------------------------------------------------
@pytest.fixture
def checkpoint_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    folder = tmp_path / "checkpoints"
    folder.mkdir()
    monkeypatch.setenv(local.CHECKPOINTS_ENV, str(folder))
    yield folder
    monkeypatch.undo()
    registry.checkpoints.refresh()


def _lying_copy(folder: Path, edit) -> None:
    """A copy of the shipped reach checkpoint with its header edited, registered (hash and all) as ``liar``."""
    source = registry.checkpoints.get("reach-medium-bc").path
    with safe_open(str(source), framework="pt") as fh:
        header = dict(fh.metadata())
    edit(header)
    path = folder / "liar.safetensors"
    save_file(load_file(str(source)), str(path), metadata=header)
    entry = {"task": "reach", "file": path.name, "sha256": file_sha256(path), "dataset": "d", "rebuild": "r"}
    (folder / "manifest.toml").write_text("[liar]\n" + "".join(f'{k} = "{v}"\n' for k, v in entry.items()))
    registry.checkpoints.refresh()


def _wider(header: dict[str, str]) -> None:
    config = json.loads(header["config"])
    config["mlp_dims"] = [d * 2 for d in config["mlp_dims"]]
    header["config"] = json.dumps(config)


@pytest.mark.parametrize(
    "edit, message",
    [
        (_wider, "its header does not describe its tensors (RuntimeError: "),
        (lambda header: header.update(config="{not json"), "its header's 'config' is not JSON"),
        (lambda header: header.pop("provenance"), "its header lacks 'provenance'"),
        (lambda header: header.update(provenance="[1, 2]"), "its header's 'provenance' is not a JSON object"),
    ],
    ids=["dims", "not-json", "no-provenance", "provenance-not-an-object"],
)
def test_a_local_checkpoint_whose_header_lies_is_one_line(checkpoint_folder: Path, capsys, edit, message):
    _lying_copy(checkpoint_folder, edit)
    assert main(["evaluate", "liar", "--episodes", "1"]) == 2
    line = _error_line(capsys)
    assert str(checkpoint_folder / "liar.safetensors") in line and message in line
