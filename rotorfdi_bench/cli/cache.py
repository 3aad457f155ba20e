"""Subcommand ``cache``: size report of the package's caches, and ``--clear``.

::

    rotorfdi-bench cache            # where the caches are and how large they are
    rotorfdi-bench cache --clear    # delete them (the machine key is kept)

The cache root is :func:`rotorfdi_bench.utils.integrity.cache_root`
(``$ROTORFDI_BENCH_CACHE``, ``$XDG_CACHE_HOME/rotorfdi_bench`` or
``~/.cache/rotorfdi_bench``). The machine key stays: it signs the designs stored in run
directories, which would otherwise all be refitted.
"""

from __future__ import annotations

import shutil
from pathlib import Path

__all__ = ["register", "cache_usage", "clear_cache"]


def _tree_size(path: Path) -> tuple[int, int]:
    """(number of files, bytes) below ``path`` (a file counts itself)."""
    if path.is_file():
        return 1, path.stat().st_size
    n = size = 0
    for p in path.rglob("*"):
        if p.is_file() and not p.is_symlink():
            n += 1
            size += p.stat().st_size
    return n, size


def cache_usage(root: Path | None = None) -> list[tuple[str, int, int]]:
    """``(entry, n_files, bytes)`` of every entry of the cache root (key file excluded)."""
    from ..utils.integrity import KEY_FILE_NAME, cache_root

    root = cache_root() if root is None else root
    if not root.is_dir():
        return []
    return [(p.name, *_tree_size(p)) for p in sorted(root.iterdir())
            if p.name != KEY_FILE_NAME]


def clear_cache(root: Path | None = None) -> tuple[int, int]:
    """Delete every cache entry below the root except the machine key; (files, bytes)."""
    from ..utils.integrity import cache_root

    root = cache_root() if root is None else root
    n = size = 0
    for name, files, nbytes in cache_usage(root):
        p = root / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
        n, size = n + files, size + nbytes
    return n, size


def _mb(nbytes: int) -> str:
    return f"{nbytes / 1e6:.1f} MB"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "cache", help="size of the caches (MMP designs, ...); --clear deletes them",
        description="Report where the caches are and how large they are; with --clear "
                    "delete them (the machine key that signs stored designs is kept).")
    p.add_argument("--clear", action="store_true", help="delete the cache entries")
    p.set_defaults(func=_cmd_cache)


def _cmd_cache(args) -> int:
    from ..utils.integrity import cache_root

    root = cache_root()
    if args.clear:
        n, size = clear_cache(root)
        print(f"cleared {root}: {n} file(s), {_mb(size)}")
        return 0
    usage = cache_usage(root)
    total = sum(u[2] for u in usage)
    print(f"cache root {root}: {sum(u[1] for u in usage)} file(s), {_mb(total)}")
    for name, files, nbytes in usage:
        print(f"  {name}: {files} file(s), {_mb(nbytes)}")
    return 0
