"""A handle of bytes in a file, checked on reading (the pool's fitted detectors)."""

from __future__ import annotations

import hashlib

__all__ = ["SharedBlob", "SharedBlobMismatch"]


class SharedBlobMismatch(ValueError):
    """A :class:`SharedBlob`'s file holds other bytes than its digest says."""


class SharedBlob:
    """Handle of bytes in a file: ``path`` (a private file of the pool's main process,
    or a design file a fit task wrote) and ``digest``, their SHA-256 hex digest, which
    :meth:`read` checks and workers memoise what they load by."""

    __slots__ = ("path", "digest")

    def __init__(self, path: str, digest: str):
        self.path = path
        self.digest = digest

    def read(self) -> bytes:
        """The bytes, checked against :attr:`digest` (:class:`SharedBlobMismatch`)."""
        with open(self.path, "rb") as f:
            data = f.read()
        if hashlib.sha256(data).hexdigest() != self.digest:
            raise SharedBlobMismatch(f"shared blob {self.path} does not hold the bytes it "
                                     "was written with")
        return data

    def __repr__(self) -> str:
        return f"SharedBlob({self.path!r}, {self.digest[:12]}...)"
