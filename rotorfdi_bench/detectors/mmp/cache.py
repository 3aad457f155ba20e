"""On-disk cache of model-matching designs, keyed by the SHA-256 of all design inputs.

A design is stored as an ``.npz`` file (no pickle: ``allow_pickle=False`` on load) named
``<digest>.npz`` in :func:`default_cache_dir`; the digest (:meth:`MMPProblem.digest`)
covers every matrix of the problem, the pole region, the solver settings and the
algorithm version, so a changed input never returns a stale design. Unreadable files
are ignored (the design is recomputed and rewritten atomically).
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np

from ...utils.jsonio import atomic_write_bytes
from .problem import MMPDesign, MMPProblem, design_mmp

__all__ = ["default_cache_dir", "cached_design_mmp"]


def default_cache_dir() -> Path:
    """``$ROTORFDI_BENCH_CACHE/mmp`` or ``~/.cache/rotorfdi_bench/mmp``."""
    root = os.environ.get("ROTORFDI_BENCH_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "rotorfdi_bench"
    return base / "mmp"


def _save_design(path: Path, design: MMPDesign) -> None:
    buf = io.BytesIO()
    np.savez(
        buf,
        L=design.L,
        V=design.V,
        L_ref=design.L_ref,
        V_ref=design.V_ref,
        gamma=np.array(design.gamma),
        status=np.array(design.solver_status),
        info=np.array(json.dumps(design.info)),
    )
    atomic_write_bytes(path, buf.getvalue())


def _load_design(path: Path) -> MMPDesign | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            return MMPDesign(
                z["L"],
                z["V"],
                z["L_ref"],
                z["V_ref"],
                float(z["gamma"]),
                str(z["status"]),
                json.loads(str(z["info"])),
            )
    except (OSError, ValueError, KeyError):
        return None


def cached_design_mmp(prob: MMPProblem, cache_dir=None, use_cache: bool = True, **solver_kw):
    """:func:`design_mmp` with a disk cache keyed by the SHA-256 of all inputs.

    Returns ``(design, from_cache, key)``.
    """
    key = prob.digest(solver_kw)
    path = (Path(cache_dir) if cache_dir is not None else default_cache_dir()) / f"{key}.npz"
    if use_cache and path.exists():
        design = _load_design(path)
        if design is not None:
            return design, True, key
    design = design_mmp(prob, **solver_kw)
    if use_cache:
        _save_design(path, design)
    return design, False, key
