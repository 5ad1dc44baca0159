"""Crash-safe file primitives: atomic replace, durable append, hashing.

Every write that others may read goes through here, so a kill -9 at any moment leaves either
the old or the new content, never a torn file (JSONL appends may leave one torn last line,
which readers drop).
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

# what atomic_write_bytes leaves behind when its process is killed mid-write (see temporary_name)
TEMPORARY = re.compile(r"\.(?P<name>.+)\.(?P<pid>[1-9][0-9]*)\.tmp")
PID_LIMIT = 1 << 22  # Linux's largest pid_max: a larger number is no process id this project wrote


class CorruptFile(ValueError):
    """A record file that cannot be read; the message names it and says what to do."""


def file_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _fsync_dir(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def temporary_name(name: str, pid: int) -> str:
    """The name :func:`atomic_write_bytes` writes ``name``'s new content under before renaming it."""
    return f".{name}.{pid}.tmp"


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Replace ``path`` with ``data`` all at once; first removes what killed writers of ``path`` left."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path.parent, of=path.name)
    tmp = path.with_name(temporary_name(path.name, os.getpid()))
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` runs on this machine (this process counts)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def remove_stale_temporaries(folder: str | Path, of: str | None = None) -> list[Path]:
    """Delete ``.<name>.<pid>.tmp`` files in ``folder`` whose writing process is gone (only those of the file
    ``of`` when it is given); returns them. A name of any other form, or a folder, is never touched."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    candidates = folder.glob(glob.escape(f".{of}.") + "*.tmp") if of is not None else folder.iterdir()
    for path in sorted(candidates):
        match = TEMPORARY.fullmatch(path.name)
        if match is None or (of is not None and match["name"] != of) or int(match["pid"]) > PID_LIMIT:
            continue
        if path.is_symlink() or not path.is_file() or pid_alive(int(match["pid"])):
            continue
        path.unlink(missing_ok=True)
        removed.append(path)
    return removed


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def atomic_write_json(path: str | Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def read_json(path: str | Path) -> Any:
    return json.loads(Path(path).read_text())


def read_record(path: str | Path, remedy: str) -> dict[str, Any]:
    """The JSON object in ``path``; :class:`CorruptFile` naming the file and ``remedy`` when it is not one."""
    path = Path(path)
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise CorruptFile(f"{path} is corrupt (not JSON: {exc.msg} at line {exc.lineno}); {remedy}") from None
    except UnicodeDecodeError:
        raise CorruptFile(f"{path} is corrupt (not UTF-8 text); {remedy}") from None
    if not isinstance(record, dict):
        raise CorruptFile(f"{path} is corrupt (a JSON {type(record).__name__}, not an object); {remedy}")
    return record


def append_jsonl(path: str | Path, rows: Iterable[dict[str, Any]]) -> None:
    lines = "".join(canonical_json(row) + "\n" for row in rows)
    if not lines:
        return
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(lines)
        fh.flush()
        os.fsync(fh.fileno())


def write_jsonl(path: str | Path, rows: Iterable[dict[str, Any]]) -> None:
    atomic_write_bytes(path, "".join(canonical_json(row) + "\n" for row in rows).encode())


def sync_jsonl(path: str | Path, rows: list[dict[str, Any]]) -> None:
    """Make the file hold exactly ``rows``: append when it holds a clean prefix, rewrite otherwise."""
    path = Path(path)
    lines = [canonical_json(row) + "\n" for row in rows]
    current = path.read_text(encoding="utf-8") if path.exists() else ""
    done, offset = 0, 0
    while done < len(lines) and current.startswith(lines[done], offset):
        offset += len(lines[done])
        done += 1
    if offset == len(current):
        append_jsonl(path, rows[done:])
    else:
        write_jsonl(path, rows)


def read_jsonl(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a JSONL file; a torn last line (from a kill mid-append) is dropped."""
    path = Path(path)
    if not path.exists():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return rows
