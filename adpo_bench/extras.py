"""Optional dependencies (the package's extras): one error type for "this needs an extra that is missing".

The CLI reports a :class:`MissingExtra` as one line naming the ``pip install`` that fixes it.
"""

from __future__ import annotations


class MissingExtra(ImportError):
    """A feature needs an optional dependency that is not installed (or does not import)."""


def install_hint(extra: str) -> str:
    return f"pip install 'adpo-bench[{extra}]'"


def require(module: str, extra: str, what: str) -> None:
    """Import ``module`` or raise :class:`MissingExtra` saying which extra ``what`` needs."""
    import importlib

    try:
        importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtra(f"{what} needs {module} ({exc}): {install_hint(extra)}") from None
