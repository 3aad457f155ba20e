"""The installed package version (a leaf module: every layer may read it).

It lives here, not in the package root, because the root re-exports the public API of
all layers: a layer importing the root would import upwards (tests/test_architecture.py).
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

__all__ = ["__version__"]

try:
    __version__ = version("rotorfdi-bench")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"
