"""Cache of fitted detectors as plain data, keyed by everything that determines a fit.

A fit of the paper's detectors on a rig's design kit costs seconds (the kit's 460
recordings through the residual generator, the MMP design), and a second run of the
same suite fits exactly the same detectors on exactly the same kits. The fit task
(:func:`~.tasks.fit_task`) therefore looks a fitted detector up here before it
prepares the kit, and stores what it fitted.

Key (:func:`fit_cache_key`): SHA-256 of the canonical JSON of the detector's class,
its code (:func:`~.identity.code_hash`: the package's code and data files, e.g. the
suite tables and the ROSS example rotor's table, and a plugin's file), its
constructor parameters (encoded exactly as below, arrays by their bytes), the design
kit's identity (:func:`~.identity.kit_identity`: the episode source's class and
``kit_key``, i.e. the resolved scenario and truth model form; the suite's calibration
count and seed; the same key as a worker's memoised kit), the numpy / scipy / Python
versions and the machine architecture, and :data:`FORMAT`. The fit itself always
runs with one BLAS thread (:func:`~.executors.task_thread_limits`), so these inputs
determine it to the bit. A detector is cached only when every one of them is known:

* its class is one of the package's, or declares ``fit_state_cacheable = True`` in its
  own class body (a user's detector without that declaration is never cached);
* its parameters and its fitted state consist of ``None``, ``bool``, ``int``,
  ``float``, ``complex``, ``str``, lists, tuples, dicts, numpy arrays of numbers or
  strings, numpy scalars and instances of the classes of the package's library layers
  (utils, physics, sim, episodes, detectors; reduced as pickle protocol 4 reduces
  them: ``__newobj__`` with a state, or the class called with arguments); anything
  else (a function, a random generator, an object of another library) makes
  :func:`encode_state` raise :class:`NotCacheable`, and the detector is simply fitted
  every time;
* the source has a string ``kit_key``.

Entry: ``<cache root>/fits/<key[:2]>/<key>.npz`` (``numpy.savez``: ``state``, the UTF-8
JSON of the encoded object graph with the key, format and fit metadata; ``data``, the
bytes of every array, one after the other) and ``<key>.npz.hmac``, the file's HMAC-SHA256
tag under this machine's key (:mod:`rotorfdi_bench.utils.integrity`). A read checks the
tag, then the key and format inside, and loads with ``allow_pickle=False``; decoding
creates only classes of those layers named in the entry (the module name is checked
before anything is imported; ``cli``, ``harness``, ``paper``, ``envs`` and any
``__main__`` never are) or the one declared class asked for, so no data runs code.
Anything that does not check out is a miss: the detector is fitted and the entry
rewritten. Writes are atomic (temporary file and rename; the
tag after the data, so a crash in between leaves an untagged entry, i.e. a miss).

``ROTORFDI_BENCH_FIT_CACHE=0`` (or ``off`` / ``no`` / ``false``) disables the cache;
:func:`~.runner.run_suite` takes ``fit_cache=False`` (CLI ``--no-fit-cache``).

Size: every change of the package's files changes every key (the fits of
``paper-8sensor`` take 271 MB, the oracle's 52 MB a rig), so the cache is bounded: after
a store, the least recently used entries (a hit touches its entry) are deleted until
the cache holds at most 80 % of :func:`fit_cache_max_bytes` (default 1 GiB,
``$ROTORFDI_BENCH_FIT_CACHE_MAX_MB``).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import platform
import sys
from pathlib import Path

import numpy as np

from ..utils.integrity import cache_root, sign, verify
from ..utils.jsonio import atomic_write_bytes, canonical_json
from .identity import code_hash, kit_identity
from .plaindata import (
    _PACKAGE_PREFIX,
    NotCacheable,
    _class_ref,
    _pack,
    _unpack,
    decode_state,
    encode_state,
)

__all__ = ["FORMAT", "NotCacheable", "encode_state", "decode_state", "fit_cache_key",
           "fit_cache_dir", "fit_cache_enabled", "fit_cache_max_bytes", "prune", "load_fit",
           "store_fit", "entry_path", "DEFAULT_MAX_BYTES"]

#: Format of the cache entries (part of every key: a new format never reads an old one).
FORMAT = 1
#: ``ROTORFDI_BENCH_FIT_CACHE`` values that disable the cache.
_OFF = frozenset({"0", "off", "no", "false"})


def fit_cache_enabled() -> bool:
    """False when ``$ROTORFDI_BENCH_FIT_CACHE`` is ``0``, ``off``, ``no`` or ``false``."""
    return os.environ.get("ROTORFDI_BENCH_FIT_CACHE", "").strip().lower() not in _OFF


#: Default bound of the cache's size, bytes (:func:`fit_cache_max_bytes`).
DEFAULT_MAX_BYTES = 1 << 30


def fit_cache_max_bytes() -> int:
    """``$ROTORFDI_BENCH_FIT_CACHE_MAX_MB`` (MiB, a number > 0) in bytes, else
    :data:`DEFAULT_MAX_BYTES`; ValueError naming the variable if it is not valid."""
    text = os.environ.get("ROTORFDI_BENCH_FIT_CACHE_MAX_MB", "").strip()
    if not text:
        return DEFAULT_MAX_BYTES
    try:
        mb = float(text)
    except ValueError:
        mb = math.nan
    if not (mb > 0 and math.isfinite(mb)):
        raise ValueError(f"ROTORFDI_BENCH_FIT_CACHE_MAX_MB must be a number of MiB > 0, "
                         f"got {text!r}")
    return int(mb * (1 << 20))


def prune(cache_dir: str | os.PathLike, max_bytes: int, keep: str | None = None) -> int:
    """Delete the least recently used entries (and their tags) of ``cache_dir`` while it
    holds more than ``max_bytes``, down to 80 % of it, never the entry of ``keep``;
    returns the number deleted. Entries that vanish meanwhile (another process) are
    skipped."""
    entries, total = [], 0
    for p in Path(cache_dir).glob("*/*.npz"):
        try:
            st = p.stat()
            size = st.st_size + p.with_name(p.name + ".hmac").stat().st_size
        except OSError:
            continue
        total += size
        if p.stem != keep:
            entries.append((st.st_mtime, size, p))
    if total <= max_bytes:
        return 0
    n = 0
    for _, size, p in sorted(entries, key=lambda e: e[0]):
        if total <= 0.8 * max_bytes:
            break
        for f in (p, p.with_name(p.name + ".hmac")):
            with contextlib.suppress(OSError):
                f.unlink()
        total -= size
        n += 1
    return n


def fit_cache_dir() -> str:
    """``<cache root>/fits`` (:func:`rotorfdi_bench.utils.integrity.cache_root`)."""
    return str(cache_root() / "fits")


# -- keys and entries ----------------------------------------------------------------------
def _declared_class(det) -> type | None:
    """``type(det)`` if its state may be cached (a package class, or declared), else None."""
    cls = type(det)
    if cls.__module__.startswith(_PACKAGE_PREFIX):
        return cls
    if cls.__dict__.get("fit_state_cacheable") is True:
        return cls
    return None


def _extra(cls: type) -> type | None:
    return None if cls.__module__.startswith(_PACKAGE_PREFIX) else cls


def fit_cache_key(det, source, suite) -> str | None:
    """Key of fitting the unfitted detector ``det`` on ``source``'s design kit for
    ``suite`` (its calibration count and seed); None if the fit cannot be cached (see
    the module docstring)."""
    cls = _declared_class(det)
    kit = kit_identity(source, suite)
    if cls is None or kit is None or "<" in kit[1]:  # a local class cannot be named again
        return None
    try:
        ref = _class_ref(cls)
        tree, arrays = encode_state(det.get_params(deep=False), _extra(cls))
    except Exception:  # NotCacheable, or get_params failed: nothing identifies the fit
        return None
    import scipy

    array_hashes = [hashlib.sha256(a.dtype.str.encode() + repr(a.shape).encode()
                                   + np.ascontiguousarray(a).tobytes()).hexdigest()
                    for a in arrays]
    text = canonical_json({
        "format": FORMAT,
        "class": ref,
        "code": code_hash(cls),
        "params": tree,
        "param_arrays": array_hashes,
        "kit": list(kit),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "python": list(sys.version_info[:2]),
        "machine": platform.machine(),
    })
    return hashlib.sha256(text.encode()).hexdigest()


def entry_path(cache_dir: str | os.PathLike, key: str) -> Path:
    """Path of the entry of ``key`` (its tag: the same name with ``.hmac`` added)."""
    return Path(cache_dir) / key[:2] / f"{key}.npz"


def _purpose(key: str) -> str:
    return f"fit:{key}"


def store_fit(cache_dir: str | os.PathLike, key: str, det, meta: dict) -> bool:
    """Store the fitted ``det`` (and the JSON-safe ``meta``) under ``key``.

    The encoding is decoded and encoded again before it is written, and stored only if
    both give the same tree and bit-identical arrays. Returns whether it was stored
    (False: not cacheable, or the write failed; the run goes on either way).
    """
    cls = _declared_class(det)
    if cls is None:
        return False
    try:
        tree, arrays = encode_state(det, _extra(cls))
        specs, data = _pack(arrays)
        again_tree, again_arrays = encode_state(decode_state(tree, _unpack(
            specs, np.frombuffer(data, dtype=np.uint8)), _extra(cls)), _extra(cls))
        if again_tree != tree or not _same_arrays(arrays, again_arrays):
            return False
        header = json.dumps({"format": FORMAT, "key": key, "class": _class_ref(cls),
                             "tree": tree, "arrays": specs, "meta": meta},
                            allow_nan=False, separators=(",", ":"))
        buf = io.BytesIO()
        np.savez(buf, state=np.frombuffer(header.encode(), dtype=np.uint8),
                 data=np.frombuffer(data, dtype=np.uint8))
        blob = buf.getvalue()
        path = entry_path(cache_dir, key)
        atomic_write_bytes(path, blob)
        atomic_write_bytes(path.with_name(path.name + ".hmac"),
                           sign(blob, _purpose(key)).encode())
        prune(cache_dir, fit_cache_max_bytes(), keep=key)
        return True
    except (NotCacheable, ValueError, OSError, TypeError):
        return False


def _same_arrays(a: list[np.ndarray], b: list[np.ndarray]) -> bool:
    return len(a) == len(b) and all(
        x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
        for x, y in zip(a, b, strict=True))


def load_fit(cache_dir: str | os.PathLike, key: str, cls: type) -> tuple[object, dict] | None:
    """The fitted detector of ``key`` (an instance of ``cls``) and its metadata, or None
    if there is no entry, or it is untagged, edited, damaged or of another format."""
    path = entry_path(cache_dir, key)
    try:
        blob = path.read_bytes()
        tag = path.with_name(path.name + ".hmac").read_text().strip()
    except OSError:
        return None
    if not verify(blob, _purpose(key), tag):
        return None
    try:
        with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
            header = json.loads(npz["state"].tobytes().decode())
            data = npz["data"]
        if (header.get("format") != FORMAT or header.get("key") != key
                or header.get("class") != _class_ref(cls)):
            return None
        det = decode_state(header["tree"], _unpack(header["arrays"], data), _extra(cls))
    except (ValueError, KeyError, TypeError, OSError, UnicodeDecodeError):
        return None
    if type(det) is not cls:
        return None
    with contextlib.suppress(OSError):
        os.utime(path)  # recently used: pruned last
    meta = header.get("meta")
    return det, (meta if isinstance(meta, dict) else {})
