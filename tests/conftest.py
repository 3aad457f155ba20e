"""Shared fixtures: models are built once per session (they are deterministic).

Design cache: every test of a session (and every subprocess it starts) uses one cache
root, ``$ROTORFDI_BENCH_CACHE`` = :func:`shared_cache_root`, so that an MMP design
(content-keyed by the SHA-256 of all its inputs, verified again on every load) is solved
once per session and not once per test module. The root lives in pytest's cache
directory (``.pytest_cache``), so that a local re-run finds the designs of the last run;
a fresh checkout (CI) starts cold. It also keeps the tests out of the user's own cache.
Writes into it are atomic and the machine key is created first-writer-wins, so parallel
test processes (pytest-xdist) may share it. A test that must see a cold cache sets its
own ``ROTORFDI_BENCH_CACHE`` (monkeypatch restores the shared one afterwards).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

#: Name of the shared cache root in pytest's cache directory.
SHARED_CACHE_NAME = "rotorfdi_bench_cache"


def shared_cache_root(config: pytest.Config, tmp_path_factory) -> Path:
    """The session's cache root (see the module docstring)."""
    if getattr(config, "cache", None) is not None:
        return Path(config.cache.mkdir(SHARED_CACHE_NAME))
    return tmp_path_factory.getbasetemp() / SHARED_CACHE_NAME  # without the cacheprovider


@pytest.fixture(scope="session", autouse=True)
def design_cache_root(request, tmp_path_factory):
    """``$ROTORFDI_BENCH_CACHE`` of the session: one shared design cache root."""
    root = shared_cache_root(request.config, tmp_path_factory)
    root.mkdir(parents=True, exist_ok=True)
    mp = pytest.MonkeyPatch()
    mp.setenv("ROTORFDI_BENCH_CACHE", str(root))
    try:
        yield root
    finally:
        mp.undo()


@pytest.fixture(scope="session")
def mmp_cache_dir(design_cache_root):
    """Directory of the MMP designs in the shared root (``<root>/mmp``)."""
    return design_cache_root / "mmp"


def share_cache_entry(src: Path, dest_dir: Path) -> None:
    """Copy a cache entry written under the shared root's machine key into ``dest_dir``
    atomically (so that a concurrent reader never sees a partial file)."""
    dest_dir.mkdir(parents=True, exist_ok=True)
    tmp = dest_dir / f".{src.name}.{os.getpid()}.tmp"
    shutil.copyfile(src, tmp)
    os.replace(tmp, dest_dir / src.name)


@pytest.fixture
def cold_design_cache(tmp_path, monkeypatch, design_cache_root):
    """An empty cache root for a test that must solve a design cold (``from_cache`` is
    False), made the test's ``$ROTORFDI_BENCH_CACHE``.

    It holds a copy of the shared root's machine key, so that the MMP designs it stores
    carry tags valid in the shared root too; they are copied there afterwards, so that
    later tests load them instead of solving them again (a design is only ever stored
    after it passed its verification, and every load verifies it again).
    """
    from rotorfdi_bench.utils.integrity import KEY_FILE_NAME, machine_key

    machine_key()  # creates the shared root's key if this is the first use
    root = tmp_path / "cold-cache"
    root.mkdir()
    shutil.copy2(design_cache_root / KEY_FILE_NAME, root / KEY_FILE_NAME)  # mode 0600 kept
    monkeypatch.setenv("ROTORFDI_BENCH_CACHE", str(root))
    yield root
    for entry in sorted((root / "mmp").glob("*.npz")):
        share_cache_entry(entry, design_cache_root / "mmp")


@pytest.fixture(scope="session")
def rig4():
    from rotorfdi_bench.physics.rig import paper_rig

    return paper_rig(4)


@pytest.fixture(scope="session")
def rig8():
    from rotorfdi_bench.physics.rig import paper_rig

    return paper_rig(8)
