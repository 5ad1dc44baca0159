"""Stores from many machines merged, and result bundles that anyone can verify."""

from __future__ import annotations

import gzip
import io
import json
import os
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from adpo_bench.cli import main
from adpo_bench.report.collect import collect
from adpo_bench.store.layout import ResultStore

from .helpers import write_suite


@pytest.fixture(scope="module")
def two_machines(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """The tiny suite's seed 0 and seed 1 run into two stores by two separate processes, and the suite file."""
    root = tmp_path_factory.mktemp("machines")
    suite = write_suite(root, n_iterations=2)
    stores = []
    for seed in (0, 1):
        store = root / f"machine{seed}"
        command = [sys.executable, "-m", "adpo_bench", "run", "--suite", str(suite), "--seeds", str(seed)]
        command += ["--results", str(store), "--no-leaderboard", "--quiet"]
        subprocess.run(command, check=True, env={**os.environ, "HF_HUB_OFFLINE": "1"}, capture_output=True)
        stores.append(store)
    return stores[0], stores[1], suite


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_stores_from_two_machines_merge_into_one_leaderboard(two_machines, tmp_path: Path, capsys) -> None:
    first, second, _ = two_machines
    merged = tmp_path / "merged"
    assert main(["merge", "--results", str(first), "--results", str(second), "--into", str(merged)]) == 0
    assert "4 cell(s) copied" in capsys.readouterr().out
    results = collect(ResultStore(merged), "tiny")
    assert sorted((c.arm, c.seed) for c in results.cells) == [("adamw", 0), ("adamw", 1), ("adapg", 0), ("adapg", 1)]
    assert results.missing == 0
    # merging again (or the same cells from a second copy) is one cell each, not a conflict
    assert main(["merge", "--results", str(first), "--results", str(second), "--into", str(merged)]) == 0
    assert "0 cell(s) copied, 4 already there" in capsys.readouterr().out
    assert main(["leaderboard", "--results", str(merged), "--output", str(tmp_path / "boards")]) == 0


def _copy_with(source: Path, target: Path, edit) -> Path:
    shutil.copytree(source, target)
    (cell,) = [p for p in target.rglob("curve.jsonl") if "/adapg/" in str(p)]
    edit(cell.parent)
    return cell.parent


def test_a_tampered_copy_is_an_error_naming_both_copies(two_machines, tmp_path: Path, capsys) -> None:
    first, _, _ = two_machines

    def tamper(cell: Path) -> None:
        curve = cell / "curve.jsonl"
        rows = [json.loads(line) for line in curve.read_text().splitlines()]
        rows[-1]["normalized_score"] += 0.01
        curve.write_text("".join(json.dumps(r) + "\n" for r in rows))

    tampered = _copy_with(first, tmp_path / "tampered", tamper)
    merged = tmp_path / "merged"
    assert main(["merge", "--results", str(first), "--results", str(tmp_path / "tampered"), "--into", str(merged)]) == 2
    line = _one_line_error(capsys)
    assert "different results" in line and str(tampered) in line and str(merged) in line


def test_a_copy_rerun_elsewhere_with_other_timings_is_the_same_cell(two_machines, tmp_path: Path, capsys) -> None:
    first, _, _ = two_machines

    def slower(cell: Path) -> None:
        curve = cell / "curve.jsonl"
        rows = [{**json.loads(line), "wall_time": 99.0} for line in curve.read_text().splitlines()]
        curve.write_text("".join(json.dumps(r) + "\n" for r in rows))

    _copy_with(first, tmp_path / "slower", slower)
    merged = tmp_path / "merged"
    assert main(["merge", "--results", str(first), "--results", str(tmp_path / "slower"), "--into", str(merged)]) == 0
    assert "2 cell(s) copied, 2 already there" in capsys.readouterr().out


def test_cells_of_different_code_are_kept_apart(two_machines, tmp_path: Path, capsys) -> None:
    first, _, _ = two_machines

    def other_code(cell: Path) -> None:
        record = json.loads((cell / "cell.json").read_text())
        record["provenance"]["git_commit"] = "0" * 40
        (cell / "cell.json").write_text(json.dumps(record))

    _copy_with(first, tmp_path / "other", other_code)
    merged = tmp_path / "merged"
    assert main(["merge", "--results", str(first), "--results", str(tmp_path / "other"), "--into", str(merged)]) == 2
    assert "kept apart" in _one_line_error(capsys)


@pytest.fixture(scope="module")
def bundle(two_machines, tmp_path_factory: pytest.TempPathFactory) -> Path:
    first, _, _ = two_machines
    path = tmp_path_factory.mktemp("bundle") / "tiny.tar.gz"
    assert main(["export", "--suite", "tiny", "--results", str(first), "--output", str(path)]) == 0
    return path


def test_a_bundle_is_the_same_bytes_when_exported_again_and_verifies(two_machines, bundle: Path, tmp_path, capsys):
    first, _, _ = two_machines
    again = tmp_path / "again.tar.gz"
    assert main(["export", "--suite", "tiny", "--results", str(first), "--output", str(again)]) == 0
    assert again.read_bytes() == bundle.read_bytes()
    capsys.readouterr()
    assert main(["verify", str(bundle)]) == 0
    assert "every sha256 matches" in capsys.readouterr().out
    with tarfile.open(bundle) as tar:
        names = tar.getnames()
    assert "bundle/MANIFEST.json" in names and "bundle/tiny/plan.json" in names
    assert not any(n.endswith("checkpoint.pt") for n in names)


def test_a_rerun_cell_is_reproduced_to_the_bit_on_the_same_machine(bundle: Path, capsys) -> None:
    assert main(["verify", str(bundle), "--rerun", "1"]) == 0
    out = capsys.readouterr().out
    assert "reproduced to the bit" in out and "(threads " in out


def _rewrite(bundle: Path, target: Path, change) -> Path:
    """A copy of ``bundle`` with its members passed through ``change(members) -> members`` (name -> TarInfo, bytes)."""
    with tarfile.open(bundle) as tar:
        members = {m.name: (m, tar.extractfile(m).read()) for m in tar.getmembers()}  # type: ignore[union-attr]
    raw = io.BytesIO()
    with tarfile.open(fileobj=raw, mode="w") as out:
        for info, data in change(members).values():
            out.addfile(info, io.BytesIO(data) if info.isfile() else None)
    target.write_bytes(gzip.compress(raw.getvalue()))
    return target


def _flip_curve(members):
    name = next(n for n in members if n.endswith("curve.jsonl"))
    info, data = members[name]
    members[name] = (info, data.replace(b"0", b"1", 1))
    return members


def _drop_curve(members):
    return {n: m for n, m in members.items() if not n.endswith("curve.jsonl") or "seed0" not in n}


def _escape(members):
    info = tarfile.TarInfo("bundle/../../escaped.txt")
    info.size = 2
    return {**members, info.name: (info, b"hi")}


def _link(members):
    info = tarfile.TarInfo("bundle/tiny/link")
    info.type, info.linkname = tarfile.SYMTYPE, "/etc/passwd"
    return {**members, info.name: (info, b"")}


@pytest.mark.parametrize(
    ("change", "says"),
    [
        (_flip_curve, "does not match its sha256"),
        (_drop_curve, "listed in the manifest but missing"),
        (_escape, "does not lie under bundle/"),
        (_link, "not a regular file"),
    ],
)
def test_a_bad_bundle_is_a_one_line_error_and_extracts_nothing_outside(bundle: Path, tmp_path, capsys, change, says):
    bad = _rewrite(bundle, tmp_path / "bad.tar.gz", change)
    before = set(tmp_path.parent.iterdir())
    assert main(["verify", str(bad)]) == 2
    assert says in _one_line_error(capsys)
    assert set(tmp_path.parent.iterdir()) == before and not (tmp_path / "escaped.txt").exists()


def test_a_bundle_naming_a_plugin_not_installed_here_is_a_one_line_error(bundle: Path, tmp_path, capsys) -> None:
    def unknown_algorithm(members):
        import hashlib

        for name, (info, data) in list(members.items()):
            if name.endswith("cell.json"):
                record = json.loads(data)
                record["cell"]["config"]["algorithm"]["name"] = "not-installed-here"
                new = json.dumps(record).encode()
                info.size = len(new)
                members[name] = (info, new)
        manifest_info, manifest = members["bundle/MANIFEST.json"]
        listed = json.loads(manifest)
        for name, (_, data) in members.items():
            short = name.removeprefix("bundle/")
            if short in listed["files"]:
                listed["files"][short] = hashlib.sha256(data).hexdigest()
        new_manifest = json.dumps(listed).encode()
        manifest_info.size = len(new_manifest)
        members["bundle/MANIFEST.json"] = (manifest_info, new_manifest)
        return members

    bad = _rewrite(bundle, tmp_path / "plugin.tar.gz", unknown_algorithm)
    assert main(["verify", str(bad), "--rerun", "1"]) == 2
    line = _one_line_error(capsys)
    assert "cannot rerun" in line and "not-installed-here" in line
