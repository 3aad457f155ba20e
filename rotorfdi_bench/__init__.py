"""rotorfdi-bench: benchmark for fault detection and isolation in gyroscopic rotor systems.

The main entry points are importable from the package itself::

    import rotorfdi_bench as rfb

    rec = rfb.make_episode("quick", seed=0)           # one labelled episode
    det = rfb.UIODetector().fit(rfb.DesignKit("quick"))
    alarms = det.predict(rec.without_truth())         # per-sample alarms
    suite = rfb.load_suite("quick")
    rfb.run_suite(suite, [rfb.DetectorSpec("uio", "uio")], "runs/quick")
    tables = rfb.load_leaderboard("runs/quick")       # pandas DataFrames

They are loaded on first access (:pep:`562` module ``__getattr__``), so that
``import rotorfdi_bench`` stays cheap (no SciPy, cvxpy or pandas). Importing the
package registers the Gymnasium environments ``RotorFDI-v0`` and
``RotorFDIIsolation-v0``::

    import gymnasium
    env = gymnasium.make("rotorfdi_bench:RotorFDI-v0")
"""

from __future__ import annotations

import importlib

from .utils.version import __version__

#: Public name -> module that defines it (imported on first access).
_LAZY = {
    # episodes and design
    "make_episode": "rotorfdi_bench.episodes.assembly",
    "make_episodes": "rotorfdi_bench.episodes.assembly",
    "Recording": "rotorfdi_bench.episodes.recording",
    "GroundTruth": "rotorfdi_bench.episodes.recording",
    "Scenario": "rotorfdi_bench.episodes.scenario",
    "get_scenario": "rotorfdi_bench.episodes.scenario",
    "DesignKit": "rotorfdi_bench.episodes.designkit",
    # detectors
    "BaseDetector": "rotorfdi_bench.detectors.base",
    "DetectionResult": "rotorfdi_bench.detectors.base",
    "get_detector": "rotorfdi_bench.detectors.registry",
    "available_detectors": "rotorfdi_bench.detectors.registry",
    "UIODetector": "rotorfdi_bench.detectors.uio",
    "MMPDetector": "rotorfdi_bench.detectors.mmp",
    "ObserverDetector": "rotorfdi_bench.detectors.observer",
    "SignalDetector": "rotorfdi_bench.detectors.signal",
    "OracleDetector": "rotorfdi_bench.detectors.oracle",
    "RiccatiDetector": "rotorfdi_bench.detectors.riccati",
    # benchmark harness
    "Suite": "rotorfdi_bench.harness.suites",
    "load_suite": "rotorfdi_bench.harness.suites",
    "DetectorSpec": "rotorfdi_bench.harness.specs",
    "run_suite": "rotorfdi_bench.harness.runner",
    "load_leaderboard": "rotorfdi_bench.harness.loading",
    "LeaderboardTables": "rotorfdi_bench.harness.loading",
}

__all__ = ["__version__", "register_envs", *_LAZY]

#: Registered horizon of the environments: frames of the defaults (1 s of ``paper-8sensor``
#: in 10 ms frames); a test checks it against the default environment.
_MAX_EPISODE_STEPS = 100


def __getattr__(name: str) -> object:
    """The public object ``name`` of :data:`_LAZY`, imported on first access."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later accesses skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


def register_envs() -> None:
    """Register ``RotorFDI-v0`` and ``RotorFDIIsolation-v0`` with Gymnasium (idempotent)."""
    from gymnasium.envs.registration import register, registry

    if "RotorFDI-v0" not in registry:
        register(
            id="RotorFDI-v0",
            entry_point="rotorfdi_bench.envs.rotor_fdi:RotorFDIEnv",
            vector_entry_point="rotorfdi_bench.envs.vector:RotorFDIVectorEnv",
            max_episode_steps=_MAX_EPISODE_STEPS,
        )
    if "RotorFDIIsolation-v0" not in registry:
        register(
            id="RotorFDIIsolation-v0",
            entry_point="rotorfdi_bench.envs.rotor_fdi:RotorFDIEnv",
            vector_entry_point="rotorfdi_bench.envs.vector:RotorFDIVectorEnv",
            kwargs={"isolation": True},
            max_episode_steps=_MAX_EPISODE_STEPS,
        )


register_envs()
