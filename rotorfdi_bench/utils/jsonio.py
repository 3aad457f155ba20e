"""JSON and atomic file I/O shared by every layer.

* :func:`atomic_write_bytes` writes a file via a temporary file and :func:`os.replace`,
  so a reader (or a run resumed after ``kill -9``) never sees a half-written file;
  :func:`write_temporary` creates and fills that temporary file (also for writers of
  many files at once, :func:`rotorfdi_bench.harness.resultio.write_files_atomically`).
* :func:`json_default` is the one ``default=`` hook of :func:`json.dumps` in the
  package: numpy scalars and arrays, complex numbers (``[real, imag]``), sets (sorted)
  and paths become JSON; anything else is a :class:`TypeError` (data that cannot be
  represented is never silently replaced).
* :func:`json_safe` is the best-effort form for data the package does not control (a
  detector's ``design_info_``, a ground truth's parameters): the same conversions as
  :func:`json_default`, and a ``repr`` string where no conversion exists, for
  non-finite floats (strict JSON has none) and for arrays too large to store inline.
* :func:`canonical_json` is the deterministic text that hashes are computed from;
  :func:`write_json` writes a readable JSON file (:func:`json_text`) atomically.

This module imports nothing from the rest of the package (it is the bottom layer).
"""

from __future__ import annotations

import json
import math
import os
import secrets
from pathlib import Path, PurePath

import numpy as np

__all__ = [
    "write_temporary",
    "atomic_write_bytes",
    "json_default",
    "json_safe",
    "canonical_json",
    "json_text",
    "write_json",
    "MAX_INLINE_ARRAY_SIZE",
]

#: Arrays with more elements are stored by :func:`json_safe` as a shape summary only.
MAX_INLINE_ARRAY_SIZE = 4096
#: Nesting depth beyond which :func:`json_safe` stores ``repr`` (guards self-references).
_MAX_DEPTH = 6


def write_temporary(path: str | os.PathLike, data: bytes) -> tuple[int, Path]:
    """Create the temporary file of an atomic write of ``path`` and write ``data`` to it.

    The file ``.<name>.<random>.tmp`` lives in the target directory (created if missing)
    and is created with mode ``0o666`` so that the kernel applies the process umask,
    exactly as for a plain ``open()``; the umask itself is never read or changed
    (changing it would affect every other thread's files). If writing fails the file is
    closed and removed.

    Returns
    -------
    fd : int
        The temporary file's descriptor, open, not yet fsynced: the caller fsyncs and
        closes it, then renames the file over ``path`` (:func:`atomic_write_bytes`).
    tmp : Path
        The temporary file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    while True:
        tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp"
        try:
            fd = os.open(tmp, flags, 0o666)
            break
        except FileExistsError:  # pragma: no cover - 48 random bits collided
            continue
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
    except BaseException:
        os.close(fd)
        os.unlink(tmp)
        raise
    return fd, tmp


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and ``os.replace`` (never half-written).

    The temporary file (:func:`write_temporary`: ``.<name>.<random>.tmp`` in the target
    directory, mode ``0o666`` under the umask) is fsynced before the rename, and is
    removed if anything fails.
    """
    fd, tmp = write_temporary(path, data)
    try:
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def json_default(obj):
    """``default=`` hook for :func:`json.dumps`: numpy, complex, sets, paths.

    Returns a JSON-representable equivalent of ``obj`` (numpy scalar -> Python
    scalar, array -> nested list, complex -> ``[real, imag]``, set -> sorted list,
    path -> string).

    Raises
    ------
    TypeError
        For any other type, naming it.
    """
    if isinstance(obj, np.generic):
        value = obj.item()
        if isinstance(value, complex):
            return [value.real, value.imag]
        return value
    if isinstance(obj, np.ndarray):
        if np.iscomplexobj(obj):
            return np.stack([obj.real, obj.imag], axis=-1).tolist()
        return obj.tolist()
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    if isinstance(obj, PurePath):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def json_safe(obj, _depth: int = 0):
    """Best-effort JSON-compatible copy of ``obj`` (never raises).

    The conversions of :func:`json_default`, applied recursively; dictionary keys
    become strings; a non-finite float becomes its ``repr`` (``"nan"``, ``"inf"``);
    an array of more than :data:`MAX_INLINE_ARRAY_SIZE` elements becomes
    ``"<array shape (...)>"``; anything else (and anything nested deeper than six
    levels) its ``repr``.
    """
    if _depth > _MAX_DEPTH:
        return repr(obj)
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return value if math.isfinite(value) else repr(value)
    if isinstance(obj, np.ndarray) and obj.size > MAX_INLINE_ARRAY_SIZE:
        return f"<array shape {obj.shape}>"
    if isinstance(obj, dict):
        return {str(k): json_safe(v, _depth + 1) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v, _depth + 1) for v in obj]
    try:
        converted = json_default(obj)
    except TypeError:
        return repr(obj)
    return json_safe(converted, _depth + 1)


def canonical_json(obj) -> str:
    """Deterministic JSON text of ``obj`` (sorted keys, no spaces) that hashes are taken of."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=json_default)


def json_text(obj) -> str:
    """The indented JSON text (sorted keys, no trailing newline) that :func:`write_json`
    writes of ``obj``; values :func:`json.dumps` cannot represent go through
    :func:`json_safe`."""
    return json.dumps(obj, indent=1, sort_keys=True, default=json_safe)


def write_json(path: str | os.PathLike, obj) -> None:
    """Write ``obj`` as indented JSON (:func:`json_text`, trailing newline) atomically."""
    atomic_write_bytes(path, (json_text(obj) + "\n").encode())
