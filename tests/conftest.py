"""Shared fixtures: models are built once per session (they are deterministic)."""

from __future__ import annotations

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

