"""Shared fixtures: models are built once per session (they are deterministic)."""

from __future__ import annotations

import importlib
import os

import matplotlib
import pytest

matplotlib.use("Agg")


@pytest.fixture(scope="session")
def rig4():
    from rotorfdi_bench.physics.rig import paper_rig

    return paper_rig(4)


@pytest.fixture(scope="session")
def rig8():
    from rotorfdi_bench.physics.rig import paper_rig

    return paper_rig(8)


def importorskip_extra(module: str, extra: str):
    """Import an optional extra's module, or skip with the pip command that installs it.

    ``.ci/run`` installs every extra the tests use and sets ``ROTORFDI_REQUIRE_EXTRAS=1``:
    a missing module is then a failure, so CI never passes by skipping these tests.
    """
    if os.environ.get("ROTORFDI_REQUIRE_EXTRAS") == "1":
        return importlib.import_module(module)
    hint = f'pip install "rotorfdi-bench[{extra}]"'
    return pytest.importorskip(module, reason=f'optional extra "{extra}" not installed ({hint})')
