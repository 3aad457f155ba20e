"""Fixtures of the hostile-input tests: an own cache root (and machine key) per test."""

from __future__ import annotations

import pytest

from rotorfdi_bench.harness.suites import load_suite


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    """Every test gets its own cache root (and so its own machine key)."""
    monkeypatch.setenv("ROTORFDI_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)


@pytest.fixture(scope="session")
def quick_scenario_dict():
    return load_suite("quick").scenario
