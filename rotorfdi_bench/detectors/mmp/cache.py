"""On-disk cache of model-matching designs, keyed by the SHA-256 of all design inputs.

A design is stored as an ``.npz`` file (no pickle: ``allow_pickle=False`` on load) named
``<digest>.npz`` in :func:`default_cache_dir`; the digest (:meth:`MMPProblem.digest`)
covers every matrix of the problem, the pole region, the solver settings and the
algorithm version, so a changed input never returns a stale design.

Integrity: an entry stores whether the design passed its independent verification
(``checks_passed``), the verification results themselves by the verification's own
key (``verifications``: :func:`cached_verified_design_mmp`), and an HMAC-SHA256 tag of
all of it under this machine's key (:mod:`rotorfdi_bench.utils.integrity`). An entry
that is damaged (e.g. a truncated ``.npz``), untagged, edited or written on another
machine is reported with its path (a warning), moved to ``<cache>/quarantine/`` and
recomputed; so is one that does not pass the verification again when the caller gives
one (``verify_design``; the MMP detector always does). A verification stored under the
caller's ``verification_key`` is not run again: the tag shows that this machine's code
computed it for this very problem (whose digest covers the design code, the
verification's included) and design, and the verification is deterministic; another
key (e.g. another speed grid) runs it and adds its result to the entry. A freshly
computed design that fails the verification is an error (never cached, never used).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ...utils.integrity import cache_root, sign, verify
from ...utils.jsonio import atomic_write_bytes
from .problem import MMPDesign, MMPProblem, design_mmp

__all__ = ["default_cache_dir", "cached_design_mmp", "cached_verified_design_mmp", "failed_checks",
           "HARD_CHECKS"]


#: Arrays of an entry, in the order they are hashed.
_ARRAYS = ("L", "V", "L_ref", "V_ref")
#: Verification results that must hold for a design to be used (``verify_mmp`` keys).
HARD_CHECKS = ("observer_stable", "poles_in_region", "hinf_bound_holds")


def default_cache_dir() -> Path:
    """``<cache root>/mmp``: ``$ROTORFDI_BENCH_CACHE``, ``$XDG_CACHE_HOME/rotorfdi_bench``
    or ``~/.cache/rotorfdi_bench`` (:func:`rotorfdi_bench.utils.integrity.cache_root`)."""
    return cache_root() / "mmp"


def failed_checks(check: dict) -> list[str]:
    """The :data:`HARD_CHECKS` that a ``verify_mmp`` result does not pass."""
    return [name for name in HARD_CHECKS if not check.get(name, False)]


def _plain(obj):
    """JSON form of the numpy scalars of a verification result (their Python value)."""
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _as_json(check: dict) -> dict:
    """A verification result as it reads back from an entry (numpy scalars as Python
    numbers; floats round-trip exactly, non-finite ones included)."""
    return json.loads(json.dumps(check, default=_plain))


def _content(design: MMPDesign, checks_passed: bool, verifications: dict) -> bytes:
    """Canonical bytes of an entry's content (what its tag covers)."""
    h = hashlib.sha256()
    for name in _ARRAYS:
        a = np.ascontiguousarray(getattr(design, name), dtype=float)
        h.update(f"{name}{a.shape}".encode())
        h.update(a.tobytes())
    meta = {
        "gamma": float(design.gamma),
        "status": str(design.solver_status),
        "info": design.info,
        "checks_passed": bool(checks_passed),
    }
    if verifications:  # entries without stored verifications keep their old content
        meta["verifications"] = verifications
    h.update(json.dumps(meta, sort_keys=True, default=str).encode())
    return h.digest()


def _save_design(path: Path, key: str, design: MMPDesign, checks_passed: bool,
                 verifications: dict | None = None) -> None:
    verifications = dict(verifications or {})
    buf = io.BytesIO()
    np.savez(
        buf,
        **{name: getattr(design, name) for name in _ARRAYS},
        gamma=np.array(design.gamma),
        status=np.array(design.solver_status),
        info=np.array(json.dumps(design.info)),
        checks_passed=np.array(bool(checks_passed)),
        verifications=np.array(json.dumps(verifications, sort_keys=True)),
        tag=np.array(sign(_content(design, checks_passed, verifications), f"mmp:{key}")),
    )
    atomic_write_bytes(path, buf.getvalue())


def _load_design(path: Path, key: str) -> tuple[MMPDesign | None, str, dict]:
    """The design of an entry, ``""`` and its stored verifications; or None, what is
    wrong with the entry and ``{}``."""
    try:
        with np.load(path, allow_pickle=False) as z:
            design = MMPDesign(
                *(np.asarray(z[name], dtype=float) for name in _ARRAYS),
                float(z["gamma"]),
                str(z["status"]),
                json.loads(str(z["info"])),
            )
            checks_passed, tag = bool(z["checks_passed"]), str(z["tag"])
            verifications = (json.loads(str(z["verifications"])) if "verifications" in z.files
                             else {})
        if not isinstance(verifications, dict):
            raise ValueError("verifications is not a JSON object")
    except Exception as exc:  # a damaged zip raises BadZipFile, EOFError, ...
        return None, f"unreadable ({type(exc).__name__}: {exc})", {}
    if not verify(_content(design, checks_passed, verifications), f"mmp:{key}", tag):
        return None, "content tag mismatch (edited, damaged or written on another machine)", {}
    return design, "", verifications


def _set_aside(path: Path, problem: str) -> None:
    dest = path.parent / "quarantine" / f"{path.name}.{os.getpid()}.{time.time_ns()}"
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(path, dest)
        where = f"moved to {dest}"
    except OSError as exc:
        where = f"could not be moved ({exc})"
    warnings.warn(
        f"MMP design cache entry {path}: {problem}; {where}; the design is recomputed",
        RuntimeWarning,
        stacklevel=3,
    )


def cached_design_mmp(
    prob: MMPProblem,
    cache_dir: str | os.PathLike | None = None,
    use_cache: bool = True,
    verify_design: Callable[[MMPDesign], dict] | None = None,
    **solver_kw: object,
) -> tuple[MMPDesign, bool, str]:
    """:func:`design_mmp` with a disk cache keyed by the SHA-256 of all inputs.

    Parameters
    ----------
    verify_design : callable(MMPDesign) -> dict, optional
        Independent verification (``verify_mmp`` of the problem); a design passes when
        every :data:`HARD_CHECKS` entry of its result is true. A cached design is
        verified again (this function stores no results; see
        :func:`cached_verified_design_mmp`); one that fails is set aside and recomputed.

    Returns
    -------
    design, from_cache, key

    Raises
    ------
    ValueError
        A freshly computed design fails the verification (naming the failed checks).
    """
    design, _, from_cache, key = cached_verified_design_mmp(
        prob, cache_dir, use_cache, verify_design, None, **solver_kw)
    return design, from_cache, key


def cached_verified_design_mmp(
    prob: MMPProblem,
    cache_dir: str | os.PathLike | None = None,
    use_cache: bool = True,
    verify_design: Callable[[MMPDesign], dict] | None = None,
    verification_key: str | None = None,
    **solver_kw: object,
) -> tuple[MMPDesign, dict | None, bool, str]:
    """:func:`cached_design_mmp` that also returns the verification result, stored in
    the entry under ``verification_key``.

    Parameters
    ----------
    verify_design : callable(MMPDesign) -> dict, optional
        As in :func:`cached_design_mmp`.
    verification_key : str, optional
        Identity of the verification (e.g. a digest of its speed grid and model family;
        the problem and the code are covered by the entry's own key). A cached entry
        holding a result under this key that passes :data:`HARD_CHECKS` returns it
        without running ``verify_design``; otherwise the verification runs, and a
        passing result is added to the entry. None: always verify, store nothing.

    Returns
    -------
    design, check, from_cache, key
        ``check`` is the verification result as JSON gives it back (numpy scalars as
        Python numbers; the same dict whether stored or fresh), None without
        ``verify_design``.
    """
    key = prob.digest(solver_kw)
    path = (Path(cache_dir) if cache_dir is not None else default_cache_dir()) / f"{key}.npz"

    def run_check(d: MMPDesign) -> dict | None:
        return _as_json(verify_design(d)) if verify_design else None

    if use_cache and path.exists():
        design, problem, stored = _load_design(path, key)
        check = stored.get(verification_key) if verification_key is not None else None
        if design is not None and verify_design and (not isinstance(check, dict)
                                                     or failed_checks(check)):
            check = run_check(design)
            if not failed_checks(check) and verification_key is not None:
                _save_design(path, key, design, True, {**stored, verification_key: check})
        if design is not None and check is not None and failed_checks(check):
            design, problem = None, f"fails the verification ({failed_checks(check)})"
        if design is not None:
            return design, check, True, key
        _set_aside(path, problem)
    design = design_mmp(prob, **solver_kw)
    check = run_check(design)
    if check is not None and failed_checks(check):
        raise ValueError(
            f"MMP design failed its verification: {failed_checks(check)} false "
            f"({check.get('verification_message', '')}); not used, not cached"
        )
    if use_cache:
        stored = {verification_key: check} if verification_key is not None and check else {}
        _save_design(path, key, design, checks_passed=check is not None, verifications=stored)
    return design, check, False, key
