"""Checkpoints pre-trained on this machine: `adpo-bench pretrain TASK --register NAME`, read back by the
registry from the local folder's manifest, usable by suites; and the plan error that names how to make
a task's checkpoint when it does not ship."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from adpo_bench import registry
from adpo_bench.checkpoints import local
from adpo_bench.cli import main
from adpo_bench.fileio import file_sha256
from adpo_bench.harness.evaluate import evaluate_checkpoint
from adpo_bench.harness.plan import plan
from adpo_bench.harness.suite import SuiteError, load_suite

from .helpers import write_suite


@pytest.fixture
def checkpoint_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    folder = tmp_path / "checkpoints"
    monkeypatch.setenv(local.CHECKPOINTS_ENV, str(folder))
    registry.checkpoints.refresh()
    yield folder
    monkeypatch.undo()
    registry.checkpoints.refresh()


def test_a_registered_pretraining_is_a_checkpoint_suites_can_use(checkpoint_folder: Path, tmp_path: Path, capsys):
    assert main(["data", "make", "reach-medium", "--quiet"]) == 0
    assert main(["pretrain", "reach", "--updates", "20", "--register", "my-reach", "--quiet"]) == 0
    assert "registered checkpoint 'my-reach'" in capsys.readouterr().out
    assert sorted(p.name for p in checkpoint_folder.iterdir()) == ["manifest.toml", "my-reach.safetensors"]
    registry.checkpoints.refresh()
    spec = registry.checkpoints.get("my-reach")
    assert registry.checkpoints.distribution("my-reach") == registry.LOCAL
    assert spec.task == "reach" and spec.sha256 == file_sha256(checkpoint_folder / "my-reach.safetensors")
    assert "--register my-reach" in spec.rebuild
    assert evaluate_checkpoint("my-reach", episodes=2)["episodes"] == 2
    suite = write_suite(tmp_path, text=_with_checkpoint("my-reach"))
    (cell,) = [c for c in plan(load_suite(str(suite))) if c.seed == 0 and c.arm == "adamw"]
    assert cell.config["checkpoint"]["sha256"] == spec.sha256


def _with_checkpoint(name: str) -> str:
    from .helpers import TINY_SUITE

    return TINY_SUITE + f'\n[tasks.reach]\ncheckpoint = "{name}"\n'


def test_register_refuses_a_name_a_package_registers(checkpoint_folder: Path, capsys):
    assert main(["pretrain", "reach", "--updates", "2", "--register", "reach-medium-bc", "--quiet"]) == 2
    assert "already registered by adpo-bench" in capsys.readouterr().err
    assert not checkpoint_folder.exists()


def test_a_manifest_entry_pointing_outside_the_folder_is_refused(checkpoint_folder: Path):
    checkpoint_folder.mkdir()
    (checkpoint_folder / "manifest.toml").write_text(
        '[sneaky]\ntask = "reach"\nfile = "../../elsewhere.safetensors"\nsha256 = "' + "0" * 64 + '"\n'
        'dataset = "x"\nrebuild = "x"\n'
    )
    registry.checkpoints.refresh()
    with pytest.raises(registry.RegistryError, match="outside|not a relative path"):
        registry.checkpoints.get("sneaky")


def test_extended_names_how_to_make_the_checkpoints_that_do_not_ship(checkpoint_folder: Path):
    with pytest.raises(SuiteError) as caught:
        plan(load_suite("extended"))
    message = str(caught.value)
    assert "kitchen-d4rl-bc" in message and "adpo-bench data fetch D4RL/kitchen/mixed-v2" in message
    assert "adpo-bench pretrain kitchen --register kitchen-d4rl-bc" in message


def test_an_unreadable_local_manifest_hides_nothing_a_package_registers(checkpoint_folder: Path):
    checkpoint_folder.mkdir()
    (checkpoint_folder / "manifest.toml").write_text("[broken\n")
    registry.checkpoints.refresh()
    assert registry.checkpoints.get("reach-medium-bc").task == "reach"
    with pytest.raises(registry.RegistryError, match="not valid TOML"):
        registry.checkpoints.get("mine")


# --- the manifest: written as TOML under a lock, its names checked, a broken one reported -----------------
def _stage(name: str) -> Path:
    staged = local.staging_path(name)
    staged.parent.mkdir(parents=True, exist_ok=True)
    staged.write_bytes(name.encode())
    return staged


def test_the_manifest_is_toml_whatever_characters_its_values_hold(checkpoint_folder: Path):
    rebuild = "adpo-bench pretrain reach --register mine --note 'caf\u00e9 \U0001f600 \"q\" \\ \t'"
    local.register("mine", _stage("mine"), task="reach", dataset="reach-medium \U00010348", rebuild=rebuild)
    entry = local.read_manifest()["mine"]
    assert entry["rebuild"] == rebuild and entry["dataset"] == "reach-medium \U00010348"
    assert (checkpoint_folder / "manifest.toml").read_text(encoding="utf-8").startswith("# Checkpoints pre-trained")


def test_two_registrations_at_once_keep_both_entries(checkpoint_folder: Path, monkeypatch: pytest.MonkeyPatch):
    import subprocess
    import sys
    import time

    staged = _stage("second")
    other = (
        "from pathlib import Path\nfrom adpo_bench.checkpoints import local\nprint('ready', flush=True)\n"
        f"local.register('second', Path({str(staged)!r}), task='reach', dataset='d', rebuild='r')\n"
    )
    read = local.read_manifest

    def read_while_another_registers() -> dict:
        entries = read()
        if proc.stdout is not None and proc.stdout.readline() == "ready\n":
            time.sleep(0.5)  # the other registration runs now, unless this one holds the manifest
        return entries

    proc = subprocess.Popen([sys.executable, "-c", other], stdout=subprocess.PIPE, text=True)
    monkeypatch.setattr(local, "read_manifest", read_while_another_registers)
    local.register("first", _stage("first"), task="reach", dataset="d", rebuild="r")
    monkeypatch.setattr(local, "read_manifest", read)
    assert proc.wait(timeout=60) == 0
    assert sorted(local.read_manifest()) == ["first", "second"]


@pytest.mark.parametrize(
    "text, reason",
    [
        ('["bad name/../x"]\ntask = "reach"\n', "checkpoint name 'bad name/../x' is not a valid name"),
        ("[broken\n", "is malformed (not valid TOML"),
        ('mine = "not a table"\n', "'mine' is not a table"),
        (b"[mine]\ntask = '\xff'\n", "is malformed (not UTF-8 text)"),
    ],
    ids=["bad-name", "not-toml", "not-a-table", "not-utf8"],
)
def test_a_malformed_manifest_is_one_line_in_list_and_its_names_refused(checkpoint_folder: Path, capsys, text, reason):
    checkpoint_folder.mkdir()
    path = checkpoint_folder / "manifest.toml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    registry.checkpoints.refresh()
    assert main(["list", "checkpoints"]) == 0
    out = capsys.readouterr().out
    assert "reach-medium-bc" in out  # the packages' checkpoints are all still there
    (line,) = [line for line in out.splitlines() if str(path) in line]
    assert line.startswith("  [<local> entries unusable: ") and reason in line
    assert "bad name" not in out.replace(line, "")
    assert main(["evaluate", "bad name/../x", "--episodes", "1"]) == 2
    (err,) = capsys.readouterr().err.strip().splitlines()
    assert err.startswith("adpo-bench: error: unknown checkpoint 'bad name/../x'") and reason in err
