"""Fault detection observer by model matching (paper Secs. 3.2.2, 3.3, 4.2; (27)-(41)).

* :mod:`.problem` - the design problem: reference (31)-(33), model matching LMIs
  (34)-(41) solved with cvxpy + clarabel, and the independent verification;
* :mod:`.solver` - the Clarabel solve with fallback settings;
* :mod:`.verify` - the independent verification (stability, region, bound, degeneracy);
* :mod:`.cache` - the on-disk design cache;
* :mod:`.detector` - :class:`MMPDetector`, the detector built on them.
"""

from __future__ import annotations

from .cache import cached_design_mmp, cached_verified_design_mmp, default_cache_dir
from .detector import MMPDetector
from .problem import (
    MMPDesign,
    MMPProblem,
    augmented_system,
    design_mmp,
    reference_design,
)
from .verify import reference_hinf_norm, verify_mmp

__all__ = [
    "MMPProblem",
    "MMPDesign",
    "reference_design",
    "design_mmp",
    "verify_mmp",
    "reference_hinf_norm",
    "augmented_system",
    "cached_design_mmp",
    "cached_verified_design_mmp",
    "MMPDetector",
    "default_cache_dir",
]
