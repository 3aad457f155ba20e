"""Gymnasium environments: ``RotorFDI-v0`` (:class:`RotorFDIEnv`) and its vector form.

They import the simulation layer only, never :mod:`rotorfdi_bench.detectors`.
"""

from .rotor_fdi import RotorFDIEnv
from .vector import RotorFDIVectorEnv

__all__ = ["RotorFDIEnv", "RotorFDIVectorEnv"]
