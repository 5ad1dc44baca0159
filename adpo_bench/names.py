"""Names that become paths: one pattern for every name, and paths that stay inside their root.

Suites, tasks, algorithms, optimizer arms and checkpoints name folders and files of the result
store and the leaderboards. A name is letters, digits, ``.``, ``_`` and ``-``, starting with a
letter or a digit (so never ``.``, ``..``, absolute or holding a separator), at most
:data:`MAX_LENGTH` characters. :func:`inside` joins such parts to a root and refuses any result,
symbolic links followed, that leaves the root.
"""

from __future__ import annotations

import re
from pathlib import Path

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
MAX_LENGTH = 128
PATTERN_TEXT = "letters, digits, '.', '_' and '-', starting with a letter or digit"
# The folder inside a result store that holds its leaderboards; no suite may take its name.
LEADERBOARDS_DIR = "leaderboards"


class InvalidName(ValueError):
    """A name that may not become a file or folder name."""


class PathEscape(ValueError):
    """A path built from names that would lie outside its root."""


def is_valid_name(value: object) -> bool:
    return isinstance(value, str) and len(value) <= MAX_LENGTH and NAME_PATTERN.fullmatch(value) is not None


def check_name(value: object, what: str, where: str) -> str:
    """``value`` when it is a valid name, else :class:`InvalidName` naming ``what`` and ``where``."""
    if not isinstance(value, str) or not is_valid_name(value):
        raise InvalidName(f"{where}: {what} {value!r} is not a valid name ({PATTERN_TEXT}, at most {MAX_LENGTH})")
    return value


def inside(root: str | Path, *parts: str) -> Path:
    """``root/parts…`` when every part is a valid name (or a relative path of them) and the result,
    resolved, lies within ``root`` resolved; else :class:`PathEscape`."""
    base = Path(root)
    for part in parts:
        pieces = part.split("/")
        if not part or not all(is_valid_name(piece) for piece in pieces):
            raise PathEscape(f"{part!r} is not a relative path of valid names ({PATTERN_TEXT}); refused under {base}")
    candidate = base.joinpath(*parts)
    resolved_root = base.resolve()
    resolved = candidate.resolve()
    if resolved != resolved_root and not resolved.is_relative_to(resolved_root):
        raise PathEscape(f"{candidate} resolves to {resolved}, outside {resolved_root}; refused")
    return candidate
