"""rotorfdi-bench: benchmark for fault detection and isolation in gyroscopic rotor systems.

Importing the package registers the Gymnasium environment ``RotorFDI-v0``::

    import gymnasium
    env = gymnasium.make("rotorfdi_bench:RotorFDI-v0")
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rotorfdi-bench")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

__all__ = ["__version__", "register_envs"]


def register_envs() -> None:
    """Register ``RotorFDI-v0`` (and its isolation variant) with Gymnasium (idempotent)."""
    from gymnasium.envs.registration import register, registry

    if "RotorFDI-v0" not in registry:
        register(
            id="RotorFDI-v0",
            entry_point="rotorfdi_bench.envs.rotor_fdi:RotorFDIEnv",
            vector_entry_point="rotorfdi_bench.envs.vector:RotorFDIVectorEnv",
        )
    if "RotorFDIIsolation-v0" not in registry:
        register(
            id="RotorFDIIsolation-v0",
            entry_point="rotorfdi_bench.envs.rotor_fdi:RotorFDIEnv",
            vector_entry_point="rotorfdi_bench.envs.vector:RotorFDIVectorEnv",
            kwargs={"isolation": True},
        )


register_envs()
