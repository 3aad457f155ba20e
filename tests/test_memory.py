"""utils.memory: the allocator policy of episode generation (no result depends on it)."""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import pytest

from rotorfdi_bench.utils.memory import OPT_OUT_VARIABLE, retain_freed_memory

_PROBE = """
import resource, sys
import numpy as np
from rotorfdi_bench.utils.memory import retain_freed_memory
on = retain_freed_memory()
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(3):  # warm: the heap grows once
    a = np.ones((10_000, 8)); b = np.ones((10_000, 8)); del a, b
f0 = faults()
for _ in range(50):  # 50 x 1.3 MB of fresh arrays, freed again
    a = np.ones((10_000, 8)); b = np.ones((10_000, 8)); del a, b
print(on, faults() - f0)
"""


def _probe(opt_out: str | None) -> tuple[bool, int]:
    env = dict(os.environ)
    env.pop(OPT_OUT_VARIABLE, None)
    if opt_out is not None:
        env[OPT_OUT_VARIABLE] = opt_out
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    return out[0] == "True", int(out[1])


@pytest.mark.skipif(platform.system() != "Linux" or not platform.libc_ver()[0] == "glibc",
                    reason="the policy applies to glibc only")
def test_freed_arrays_are_reused_without_page_faults():
    on, faults = _probe(None)
    assert on
    # 50 x 2 arrays of 640 kB would fault in ~16000 pages if returned to the OS each time
    assert faults < 500
    off, faults_off = _probe("0")
    assert not off
    # glibc's default policy: fresh pages (the cost avoided)
    assert faults_off > 5 * max(faults, 100)


def test_idempotent():
    assert retain_freed_memory() == retain_freed_memory()
