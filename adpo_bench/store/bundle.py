"""Result bundles: a suite's finished cells in one archive that anyone can check.

``adpo-bench export`` writes a gzipped tar whose members all lie under ``bundle/``: the suite's plan
(its finished cells only), each finished cell's records (``cell.json``, ``curve.jsonl``,
``iterations.jsonl``, ``summary.json``, ``diverged.json``; ``checkpoint.pt`` only when asked) and
``MANIFEST.json`` with the sha256 of every other member. The archive is a pure function of the
files (sorted members, zero times and owners), so exporting twice gives the same bytes.

Reading one (:func:`open_bundle`) trusts nothing: every member must be a regular file with a plain
relative name under ``bundle/`` (no absolute path, no ``..``, no link or device), the manifest must
list exactly the other members, and every hash must match; anything else is a one-line
:class:`BundleError` and nothing lands outside the target folder.
"""

from __future__ import annotations

import gzip
import hashlib
import io
import json
import tarfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from adpo_bench.fileio import atomic_write_bytes, canonical_json
from adpo_bench.names import inside
from adpo_bench.store.layout import FINISHED, RECORD_FILES, ResultStore

ROOT = "bundle"
MANIFEST = "MANIFEST.json"
CHECKPOINTS = ("checkpoint.pt",)
MAX_MEMBERS = 200_000


class BundleError(ValueError):
    """A bundle that cannot be trusted or read; the message says which member and why."""


@dataclass(frozen=True)
class Bundle:
    """An opened, checked bundle: its suite and a result store holding its cells."""

    suite: str
    store: ResultStore
    files: dict[str, str]  # member name under bundle/ -> sha256


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def bundle_members(store: ResultStore, suite: str, *, with_checkpoints: bool = False) -> dict[str, bytes]:
    """Every member of the suite's bundle but the manifest: name under ``bundle/`` -> bytes."""
    plan = store.read_plan(suite)
    if plan is None:
        raise BundleError(f"no results for suite {suite!r} under {store.root} (run it first)")
    members: dict[str, bytes] = {}
    finished = []
    for record, cell_dir in store.planned_cells(suite):
        if cell_dir.status() not in FINISHED:
            continue
        finished.append(record)
        for name in RECORD_FILES + (CHECKPOINTS if with_checkpoints else ()):
            path = cell_dir.path / name
            if path.exists():
                members[f"{suite}/{record['relpath']}/{name}"] = path.read_bytes()
    if not finished:
        raise BundleError(f"suite {suite!r} under {store.root} has no finished cell to export")
    members[f"{suite}/plan.json"] = (json.dumps({**plan, "cells": finished}, indent=2, sort_keys=True) + "\n").encode()
    return members


def _tar_bytes(members: dict[str, bytes]) -> bytes:
    raw = io.BytesIO()
    with tarfile.open(fileobj=raw, mode="w", format=tarfile.PAX_FORMAT) as tar:
        for name in sorted(members):
            info = tarfile.TarInfo(f"{ROOT}/{name}")
            info.size, info.mtime, info.mode = len(members[name]), 0, 0o644
            tar.addfile(info, io.BytesIO(members[name]))
    return gzip.compress(raw.getvalue(), mtime=0)


def export_bundle(store: ResultStore, suite: str, output: str | Path, *, with_checkpoints: bool = False) -> Path:
    members = bundle_members(store, suite, with_checkpoints=with_checkpoints)
    manifest = {"suite": suite, "files": {name: _sha256(data) for name, data in sorted(members.items())}}
    members[MANIFEST] = (canonical_json(manifest) + "\n").encode()
    output = Path(output)
    atomic_write_bytes(output, _tar_bytes(members))
    return output


def _member_name(member: tarfile.TarInfo, bundle: Path) -> str:
    if not member.isfile():
        raise BundleError(f"{bundle}: member {member.name!r} is not a regular file (links and devices are refused)")
    parts = PurePosixPath(member.name).parts
    if member.name.startswith("/") or ".." in parts or len(parts) < 2 or parts[0] != ROOT or "\\" in member.name:
        raise BundleError(f"{bundle}: member {member.name!r} does not lie under {ROOT}/ (refused)")
    return "/".join(parts[1:])


def _read_members(bundle: Path) -> dict[str, bytes]:
    try:
        with tarfile.open(bundle, mode="r:*") as tar:
            members = tar.getmembers()
            if len(members) > MAX_MEMBERS:
                raise BundleError(f"{bundle}: {len(members)} members, more than a bundle holds ({MAX_MEMBERS})")
            out: dict[str, bytes] = {}
            for member in members:
                name = _member_name(member, bundle)
                if name in out:
                    raise BundleError(f"{bundle}: member {member.name!r} appears twice")
                handle = tar.extractfile(member)
                out[name] = handle.read() if handle is not None else b""
            return out
    except (tarfile.TarError, OSError, EOFError, gzip.BadGzipFile) as exc:
        raise BundleError(f"{bundle}: not a readable bundle ({exc})") from None


def _checked_manifest(bundle: Path, members: dict[str, bytes]) -> tuple[str, dict[str, str]]:
    if MANIFEST not in members:
        raise BundleError(f"{bundle}: no {ROOT}/{MANIFEST}")
    try:
        manifest = json.loads(members.pop(MANIFEST))
        suite, files = manifest["suite"], manifest["files"]
    except (ValueError, KeyError, TypeError):
        raise BundleError(f"{bundle}: {ROOT}/{MANIFEST} is not a manifest") from None
    if not isinstance(suite, str) or not isinstance(files, dict):
        raise BundleError(f"{bundle}: {ROOT}/{MANIFEST} is not a manifest")
    missing = sorted(set(files) - set(members))
    if missing:
        raise BundleError(f"{bundle}: {ROOT}/{missing[0]} is listed in the manifest but missing")
    unlisted = sorted(set(members) - set(files))
    if unlisted:
        raise BundleError(f"{bundle}: {ROOT}/{unlisted[0]} is not listed in the manifest")
    for name, digest in sorted(files.items()):
        if _sha256(members[name]) != digest:
            raise BundleError(f"{bundle}: {ROOT}/{name} does not match its sha256 in the manifest (changed or damaged)")
    return suite, files


def open_bundle(bundle: str | Path, into: str | Path) -> Bundle:
    """Check ``bundle`` completely, then write its files under ``into`` (a result store)."""
    bundle = Path(bundle)
    members = _read_members(bundle)
    suite, files = _checked_manifest(bundle, members)
    store = ResultStore(into)
    store.suite_dir(suite)  # the manifest's suite must be a valid name
    for name, data in members.items():
        if not name.startswith(f"{suite}/"):
            raise BundleError(f"{bundle}: {ROOT}/{name} lies outside the suite {suite!r} it names")
        atomic_write_bytes(inside(store.root, *PurePosixPath(name).parts), data)
    if store.read_plan(suite) is None:
        raise BundleError(f"{bundle}: no {ROOT}/{suite}/plan.json")
    return Bundle(suite, store, files)


def cell_records(bundle: Bundle) -> list[dict[str, Any]]:
    """The bundle's cells as its plan lists them."""
    plan = bundle.store.read_plan(bundle.suite)
    return list(plan["cells"]) if plan else []
