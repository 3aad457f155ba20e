"""Identities of code and detectors: the hashes that decide what a resumed run may reuse.

A result file is reused only for the same detector class, parameters *and* code, so a
detector's run-directory key (:func:`detector_key`) combines

* :func:`params_hash` - class and ``get_params()`` (``canonical_json`` of them),
* :func:`code_hash` - the package's code and data files (:func:`source_hash`), plus the
  file that defines the class when it lives outside the package (a user's plugin).

:func:`source_hash` is the one hash of the package's files: the fit cache's keys
(:func:`~.fit_cache.fit_cache_key`, through :func:`code_hash`), the episode cache's key
and the manifest's ``source_hash`` use it too.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import re
from pathlib import Path

from ..utils.jsonio import canonical_json, json_safe
from .specs import DetectorSpec

__all__ = ["files_hash", "source_hash", "code_hash", "params_hash", "spec_params_hash",
           "kit_identity", "detector_key", "safe_label"]

#: Root of the installed package: every file below it is hashed by :func:`source_hash`.
PACKAGE_ROOT = Path(__file__).resolve().parents[1]


def files_hash(root: Path) -> str:
    """Hash of every file below ``root`` (relative path and bytes, in sorted order), except
    bytecode (``__pycache__``, ``*.pyc``): Python sources and data files alike."""
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.suffix == ".pyc" or "__pycache__" in p.parts or not p.is_file():
            continue
        h.update(str(p.relative_to(root)).encode() + b"\0")
        try:
            h.update(p.read_bytes())
        except OSError:
            pass
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def source_hash() -> str:
    """Hash of the package's code and data files (:func:`files_hash` of
    :data:`PACKAGE_ROOT`): detects changes between resumed runs and cached fits.

    The data files count as much as the sources: a suite table or a rig's data (e.g. the
    ROSS example rotor) changes what a detector is fitted on and scored with. Computed
    once per process: the imported package cannot change while it runs.
    """
    return files_hash(PACKAGE_ROOT)


def code_hash(cls: type) -> str:
    """Hash of the code a detector class runs.

    The package's code and data files (:func:`source_hash`), plus the file defining the
    class when it lives outside the package (a user's plugin), so an edited plugin is
    never scored with results of its previous version.
    """
    h = hashlib.sha256(source_hash().encode())
    if not cls.__module__.startswith("rotorfdi_bench"):
        try:
            h.update(Path(inspect.getsourcefile(cls)).read_bytes())
        except (TypeError, OSError):  # built in C, or no file: the class name must do
            h.update(f"{cls.__module__}.{cls.__qualname__}".encode())
    return h.hexdigest()[:16]


def params_hash(det, spec: DetectorSpec) -> tuple[str, str]:
    """``(hash, qualified class name)`` of an unfitted detector's class and parameters.

    A detector without ``get_params`` is identified by its spec's parameters.
    """
    cls = type(det)
    qual = f"{cls.__module__}.{cls.__qualname__}"
    try:
        params = det.get_params()
    except Exception:  # a detector without get_params: its spec params identify it
        params = spec.params
    text = canonical_json({"class": qual, "params": json_safe(params)})
    return hashlib.sha256(text.encode()).hexdigest()[:12], qual


def spec_params_hash(spec: DetectorSpec) -> str:
    """Hash of a spec's name and parameters (a detector that could not be built)."""
    text = canonical_json({"name": spec.name, "params": json_safe(spec.params)})
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def kit_identity(source, suite) -> tuple[str, str, str, int, int] | None:
    """What determines the design kit of a fit on ``source`` for ``suite``
    (:func:`~.tasks.prepared_kit`): the source's class (module, qualified name), its
    ``kit_key`` (e.g. the resolved scenario and truth model form) and the suite's
    calibration count and seed; None for a source without a string ``kit_key`` (nothing
    tells two such sources apart). The key of a worker's memoised kit
    (:func:`~.tasks.worker_kit`) and part of every fit cache key
    (:func:`~.fit_cache.fit_cache_key`)."""
    key = getattr(source, "kit_key", None)
    if not isinstance(key, str):
        return None
    cls = type(source)
    return (cls.__module__, cls.__qualname__, key, int(suite.n_calibration_episodes),
            int(suite.calibration_seed))


def safe_label(label: str) -> str:
    """``label`` with every run of characters outside ``[A-Za-z0-9_.-]`` replaced by ``_``."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_.") or "detector"


def detector_key(label: str, phash: str, chash: str) -> str:
    """Run-directory key ``<safe label>-<params hash>-<first 8 of the code hash>``."""
    return f"{safe_label(label)}-{phash}-{chash[:8]}"
