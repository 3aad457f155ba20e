"""TOML reading shared by every layer (suite files, scenario files).

The standard library has :mod:`tomllib` from Python 3.11 on; on Python 3.10 the
same parser is the ``tomli`` package (a dependency for ``python_version < "3.11"``
in ``pyproject.toml``). Both raise their own ``TOMLDecodeError``; :func:`read_toml`
turns it into a :class:`ValueError` that names the file, so callers catch one
exception type for every bad input.

This module imports nothing from the rest of the package (it is the bottom layer).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, Protocol

if sys.version_info >= (3, 11):
    import tomllib as _toml
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as _toml

__all__ = ["TOMLDecodeError", "loads_toml", "read_toml"]

#: The decoder's error class (``tomllib.TOMLDecodeError`` or ``tomli.TOMLDecodeError``).
TOMLDecodeError = _toml.TOMLDecodeError


class _Readable(Protocol):
    """A path-like resource: :class:`pathlib.Path` or an ``importlib.resources`` Traversable."""

    def read_text(self, encoding: str | None = ...) -> str: ...


def loads_toml(text: str, source: str = "<string>") -> dict[str, Any]:
    """Parse TOML text; a syntax error becomes ``ValueError`` naming ``source``."""
    try:
        return _toml.loads(text)
    except TOMLDecodeError as exc:
        raise ValueError(f"TOML file {source}: {exc}") from exc


def read_toml(path: str | os.PathLike | _Readable) -> dict[str, Any]:
    """Read and parse a TOML file (a path or an ``importlib.resources`` Traversable), UTF-8."""
    resource = path if hasattr(path, "read_text") else Path(path)
    return loads_toml(resource.read_text(encoding="utf-8"), source=str(path))

