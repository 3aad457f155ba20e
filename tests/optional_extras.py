"""Optional extras in tests: skip locally when absent, fail in CI.

A plain module (not conftest.py: ``tests/hostile/conftest.py`` would shadow the name
``conftest`` when the whole suite is collected).
"""

from __future__ import annotations

import importlib
import os

import pytest

__all__ = ["importorskip_extra"]


def importorskip_extra(module: str, extra: str):
    """Import an optional extra's module, or skip with the pip command that installs it.

    ``.ci/run`` installs every extra the tests use and sets ``ROTORFDI_REQUIRE_EXTRAS=1``:
    a missing module is then a failure, so CI never passes by skipping these tests.
    """
    if os.environ.get("ROTORFDI_REQUIRE_EXTRAS") == "1":
        return importlib.import_module(module)
    hint = f'pip install "rotorfdi-bench[{extra}]"'
    return pytest.importorskip(module, reason=f'optional extra "{extra}" not installed ({hint})')
