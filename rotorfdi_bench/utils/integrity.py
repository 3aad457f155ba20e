"""The user cache directory and a per-machine key that signs what the package reads back.

Files the package writes and later trusts (stored detector designs, cached episodes,
cached MMP designs) carry an HMAC-SHA256 tag computed with a secret key that never
leaves this machine (:func:`machine_key`). A file without a valid tag, received from
another machine or edited by hand, is never trusted: pickles are not unpickled, labels
are not read; the caller recomputes it. The tag says "this machine wrote exactly these
bytes"; it is no protection against someone who can read the key file (mode 0600 in
the user's cache directory).

Cache location (:func:`cache_root`): ``$ROTORFDI_BENCH_CACHE`` if set, else
``$XDG_CACHE_HOME/rotorfdi_bench``, else ``~/.cache/rotorfdi_bench``.

This module imports nothing from the rest of the package (bottom layer).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
from pathlib import Path

__all__ = ["cache_root", "machine_key", "sign", "verify", "sha256_hex", "KEY_FILE_NAME"]

#: Name of the key file in :func:`cache_root`.
KEY_FILE_NAME = "machine-key"
_KEY_BYTES = 32
_KEYS: dict[str, bytes] = {}


def cache_root() -> Path:
    """Root of the package's caches (see the module docstring for the order)."""
    root = os.environ.get("ROTORFDI_BENCH_CACHE")
    if root:
        return Path(root)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".cache"
    return base / "rotorfdi_bench"


def _check_key_file(path: Path) -> None:
    st = path.stat()
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        raise ValueError(f"key file {path} belongs to another user (uid {st.st_uid}); "
                         "delete it so that a new key is created")
    if stat.S_IMODE(st.st_mode) & 0o077:
        raise ValueError(f"key file {path} is readable by others (mode "
                         f"{stat.S_IMODE(st.st_mode):o}); run: chmod 600 {path}")


def _create_key(path: Path) -> None:
    """Create ``path`` with a fresh random key, mode 0600, atomically (first writer wins)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(8)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(secrets.token_bytes(_KEY_BYTES))
            fh.flush()
            os.fsync(fh.fileno())
        try:
            os.link(tmp, path)  # fails if another process created the key first
        except FileExistsError:
            pass
    finally:
        os.unlink(tmp)


def machine_key() -> bytes:
    """The secret key of this machine and user (created on first use, mode 0600).

    Raises
    ------
    ValueError
        The key file belongs to another user or is readable by others.
    """
    path = cache_root() / KEY_FILE_NAME
    cached = _KEYS.get(str(path))
    if cached is not None:
        return cached
    if not path.is_file():
        _create_key(path)
    _check_key_file(path)
    key = path.read_bytes()
    if len(key) != _KEY_BYTES:
        raise ValueError(f"key file {path} is damaged ({len(key)} bytes, expected "
                         f"{_KEY_BYTES}); delete it so that a new key is created")
    _KEYS[str(path)] = key
    return key


def sign(data: bytes, purpose: str) -> str:
    """Hex HMAC-SHA256 tag of ``data`` for ``purpose`` (e.g. ``"design:<key>"``)."""
    return hmac.new(machine_key(), purpose.encode() + b"\0" + data, hashlib.sha256).hexdigest()


def verify(data: bytes, purpose: str, tag) -> bool:
    """Whether ``tag`` is this machine's tag of ``data`` for ``purpose`` (constant time)."""
    if not isinstance(tag, str) or not tag:
        return False
    return hmac.compare_digest(sign(data, purpose), tag)


def sha256_hex(data: bytes) -> str:
    """Hex SHA-256 of ``data`` (content hash of files that are shared between machines)."""
    return hashlib.sha256(data).hexdigest()
