"""Checked output paths of the command line (``argparse`` types).

Each check turns a path that cannot work into a one-line ``argparse`` error (exit
code 2) naming the option, the value and what is allowed, before any work is done:
an existing file where a directory is wanted, a directory where a file is wanted,
a parent that is a file, or a place the user may not write to.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

__all__ = ["output_dir", "png_file"]


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_creatable(path: Path, what: str) -> None:
    """``path`` (missing) can be created: its nearest existing ancestor is a writable dir."""
    anc = _nearest_existing(path)
    if not anc.is_dir():
        raise argparse.ArgumentTypeError(
            f"{what} {str(path)!r}: {str(anc)!r} is a file, not a directory")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(
            f"{what} {str(path)!r}: cannot be created, {str(anc)!r} is not writable")


def output_dir(text: str) -> str:
    """An output directory: an existing writable directory, or one that can be created."""
    if not text:
        raise argparse.ArgumentTypeError("expected a directory path, got ''")
    p = Path(text)
    if p.exists():
        if not p.is_dir():
            raise argparse.ArgumentTypeError(
                f"directory {text!r} is an existing file; give a directory")
        if not os.access(p, os.W_OK | os.X_OK):
            raise argparse.ArgumentTypeError(f"directory {text!r} is not writable")
    else:
        _check_creatable(p, "directory")
    return text


def png_file(text: str) -> str:
    """An output ``.png`` file: not a directory, in a writable (or creatable) directory."""
    p = Path(text)
    if p.is_dir() or text.endswith(("/", os.sep)):
        raise argparse.ArgumentTypeError(f"{text!r} is a directory; give a file name "
                                         "ending in .png")
    if p.suffix.lower() != ".png":
        raise argparse.ArgumentTypeError(f"{text!r} must end in .png (the file written "
                                         "is exactly this name)")
    if p.exists() and not os.access(p, os.W_OK):
        raise argparse.ArgumentTypeError(f"file {text!r} is not writable")
    parent = p.parent if str(p.parent) else Path(".")
    if parent.exists():
        if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
            raise argparse.ArgumentTypeError(f"{text!r}: directory {str(parent)!r} is not "
                                             "writable")
    else:
        _check_creatable(parent, "directory")
    return text
