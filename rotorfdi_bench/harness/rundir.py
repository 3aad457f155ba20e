"""The run directory: every path in it, the manifest, stored designs and result files.

Layout of a run directory ``OUT`` (all files written atomically)::

    run.json                              manifest: suite, detectors (label, key, ...), versions
    .lock                                 held (flock) by the one process running in OUT
    designs/<key>.rig<R>.pkl              detector fitted on rig R (pickle; reused on resume
                                          only if signed by this machine, see stored_design)
    designs/<key>.rig<R>.json             its design metadata (threshold, design_info, times,
                                          rig, pickle_hmac: the pickle's tag)
    designs/<key>.rig<R>.fit_error.json   why its fit failed (removed by a later success)
    results/<key>/<episode:06d>.json      one scored (detector, test episode) pair with its
                                          ``rig`` (reused only on the same rig),
                                          result_version and content_sha256 (checked on read)
    quarantine/results/<key>/...          result files set aside as damaged or foreign
    examples/<key>/<episode:06d>.npz      decimated example traces for the report
    episodes.csv, leaderboard.csv,        tables rebuilt from the result files
    leaderboard_by_speed_band.csv, leaderboard_by_fault_type.csv, leaderboard_by_rig.csv
    report/                               report figures (default place)

``<key>`` is :func:`rotorfdi_bench.harness.identity.detector_key`, ``<R>`` the rig's
``rig_seed`` (:mod:`rotorfdi_bench.harness.rigs`; the methods called without ``rig`` use
the rig-less names ``designs/<key>.pkl`` etc.). Nothing else in the package builds
these paths.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from ..utils.integrity import sha256_hex, sign, verify
from ..utils.jsonio import atomic_write_bytes, canonical_json, json_safe, json_text, write_json
from .identity import source_hash
from .suites import Suite

__all__ = ["RunDir", "RESULT_VERSION", "TABLE_FILES", "RESULT_REQUIRED_KEYS",
           "load_manifest", "load_results", "result_content_hash", "seal_result", "sealed_result"]

#: Format version of the per-episode result files (bump on incompatible change).
RESULT_VERSION = 1
#: Table files rebuilt from the results: name -> file name.
TABLE_FILES = {
    "episodes": "episodes.csv",
    "leaderboard": "leaderboard.csv",
    "by_speed_band": "leaderboard_by_speed_band.csv",
    "by_fault_type": "leaderboard_by_fault_type.csv",
    "by_rig": "leaderboard_by_rig.csv",
    "confusion": "confusion.csv",
}

#: Keys every stored result file has (any status).
RESULT_REQUIRED_KEYS = ("episode", "seed", "detector_key", "status", "error",
                        "result_version", "content_sha256")


def result_content_hash(row: dict) -> str:
    """SHA-256 of the canonical JSON of a result row without its ``content_sha256``."""
    body = {k: v for k, v in row.items() if k != "content_sha256"}
    return sha256_hex(canonical_json(body).encode())


def sealed_result(row: dict) -> tuple[dict, bytes]:
    """``row`` as it reads back from its result file, with ``result_version`` and
    ``content_sha256``; and that file's bytes.

    The row is serialised once, as the file's text (:func:`~rotorfdi_bench.utils.jsonio.json_text`,
    the text :func:`~rotorfdi_bench.utils.jsonio.write_json` writes); the sealed row is
    that text read back (numpy scalars become Python numbers), so the hash is taken of
    exactly what the reader reads, and the file is the text with the ``content_sha256``
    entry inserted at its sorted place.
    """
    body = {k: v for k, v in row.items() if k != "content_sha256"}
    body["result_version"] = RESULT_VERSION
    try:
        text = json_text(body)
    except TypeError:  # a dict with keys of several types (they do not sort): as read back
        body = json.loads(json.dumps(body, default=json_safe))
        text = json_text(body)
    sealed = json.loads(text)
    digest = result_content_hash(sealed)
    # before the first top-level key after it (there is one: result_version); a top-level
    # entry starts a line with exactly one space (indent=1), nested ones with more
    after = next(k for k in sealed if k > "content_sha256")
    at = text.index(f"\n {json.dumps(after)}: ")
    text = f'{text[:at]}\n "content_sha256": "{digest}",{text[at:]}'
    sealed["content_sha256"] = digest
    return sealed, (text + "\n").encode()


def seal_result(row: dict) -> dict:
    """``row`` as it reads back from JSON, with ``result_version`` and ``content_sha256``
    (:func:`sealed_result` without the file's bytes)."""
    return sealed_result(row)[0]


def _result_problem(path: Path, key: str) -> tuple[dict | None, str]:
    """The row of a result file and ``""``, or ``None`` and what is wrong with it."""
    try:
        row = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return None, f"not readable JSON ({exc})"
    if not isinstance(row, dict):
        return None, f"not a JSON object (a {type(row).__name__})"
    if row.get("result_version") != RESULT_VERSION:
        return None, (f"result_version {row.get('result_version')!r}, this version reads "
                      f"{RESULT_VERSION}")
    missing = [k for k in RESULT_REQUIRED_KEYS if k not in row]
    if missing:
        return None, f"missing keys {missing}"
    if row["detector_key"] != key or row["episode"] != int(path.stem):
        return None, (f"belongs to detector {row['detector_key']!r} episode "
                      f"{row['episode']!r}, not to {key!r} episode {int(path.stem)}")
    if row["content_sha256"] != result_content_hash(row):
        return None, "content hash mismatch (edited or damaged)"
    return row, ""


#: Run-directory locks held by this process: lock path -> who holds it.
_HELD_LOCKS: dict[str, str] = {}


class RunDir:
    """Paths and file access of one run directory (see the module docstring).

    Parameters
    ----------
    root : path
        The run directory (``--out``); need not exist yet.
    """

    def __init__(self, root: str | os.PathLike, log: Callable[[str], None] | None = None):
        self.root = Path(root)
        self.log = log if log is not None else _stderr

    @property
    def quarantine_dir(self) -> Path:
        """Where damaged or foreign files are moved (never read again)."""
        return self.root / "quarantine"

    # -- paths -----------------------------------------------------------------------
    @property
    def manifest_path(self) -> Path:
        return self.root / "run.json"

    @staticmethod
    def design_name(key: str, rig: int | None = None) -> str:
        """``<key>.rig<R>`` (``<key>`` without a rig): the stem of a design's files."""
        return key if rig is None else f"{key}.rig{int(rig)}"

    def design_pickle(self, key: str, rig: int | None = None) -> Path:
        return self.root / "designs" / f"{self.design_name(key, rig)}.pkl"

    def design_meta_path(self, key: str, rig: int | None = None) -> Path:
        return self.root / "designs" / f"{self.design_name(key, rig)}.json"

    def fit_error_path(self, key: str, rig: int | None = None) -> Path:
        return self.root / "designs" / f"{self.design_name(key, rig)}.fit_error.json"

    def results_dir(self, key: str) -> Path:
        return self.root / "results" / key

    def result_path(self, key: str, index: int) -> Path:
        return self.results_dir(key) / f"{int(index):06d}.json"

    def examples_dir(self, key: str) -> Path:
        return self.root / "examples" / key

    def example_path(self, key: str, index: int) -> Path:
        return self.examples_dir(key) / f"{int(index):06d}.npz"

    def table_path(self, name: str) -> Path:
        """Path of table ``name`` (a key of :data:`TABLE_FILES`)."""
        if name not in TABLE_FILES:
            raise ValueError(f"table: {name!r} is not one of {sorted(TABLE_FILES)}")
        return self.root / TABLE_FILES[name]

    @property
    def report_dir(self) -> Path:
        return self.root / "report"

    # -- reading ---------------------------------------------------------------------
    def is_run(self) -> bool:
        """Whether the directory holds a manifest."""
        return self.manifest_path.is_file()

    def manifest(self) -> dict:
        """``run.json`` (ValueError if the directory is not a run directory or it is damaged)."""
        if not self.is_run():
            raise ValueError(f"{self.root} is not a run directory (no run.json)")
        data = _read_json_object(self.manifest_path)
        if data is None:
            raise ValueError(f"{self.manifest_path} is damaged (not a JSON object); the run "
                             "directory cannot be used: delete it or use another --out")
        return data

    def design_meta(self, key: str, rig: int | None = None) -> dict:
        """Design metadata of ``key`` on ``rig`` (empty if it was never designed here or is
        damaged)."""
        p = self.design_meta_path(key, rig)
        return (_read_json_object(p) or {}) if p.is_file() else {}

    def fit_error(self, key: str, rig: int | None = None) -> str | None:
        """Stored fit error message of ``key`` on ``rig``; None if no fit error is stored."""
        p = self.fit_error_path(key, rig)
        if not p.is_file():
            return None
        return str((_read_json_object(p) or {}).get("error", "fit failed"))

    def store_design(self, key: str, blob: bytes, meta: dict, rig: int | None = None) -> None:
        """Write a fitted detector's pickle and its metadata, signed with the machine key.

        The metadata gets ``pickle_hmac``, the HMAC-SHA256 tag of the pickle
        (:func:`rotorfdi_bench.utils.integrity.sign`); the pickle is written first, so a
        crash in between leaves an unsigned pickle, which is never loaded.
        """
        atomic_write_bytes(self.design_pickle(key, rig), blob)
        self.store_design_meta(key, meta, sign(blob, self.design_purpose(key, rig)), rig)

    def design_purpose(self, key: str, rig: int | None = None) -> str:
        """What a design pickle's tag is made for (:func:`~rotorfdi_bench.utils.integrity.sign`)."""
        return f"design:{self.design_name(key, rig)}"

    def store_design_meta(self, key: str, meta: dict, tag: str, rig: int | None = None
                          ) -> None:
        """Write the metadata of a design pickle already written (by a fit task, see
        :func:`~.tasks.fit_task`) with ``tag``, its tag for :meth:`design_purpose`."""
        write_json(self.design_meta_path(key, rig), {**meta, "pickle_hmac": tag})

    def stored_design(self, key: str, log: Callable[[str], None] | None = None,
                      rig: int | None = None) -> bytes | None:
        """Bytes of a stored fitted detector, or None (the detector is then fitted again).

        Unpickling runs code named in the file, so a pickle is loaded only if its
        metadata carries this machine's tag of exactly these bytes (:meth:`store_design`):
        a design received with a run directory from elsewhere, or edited, is refused
        unread (and ``log`` is told why). A signed one that fails to unpickle (for
        example because the detector class changed) is fitted again too.
        """
        pkl = self.design_pickle(key, rig)
        if not (pkl.is_file() and self.design_meta_path(key, rig).is_file()):
            return None
        blob = pkl.read_bytes()
        try:
            tag = self.design_meta(key, rig).get("pickle_hmac")
        except (OSError, ValueError, AttributeError):
            tag = None
        if not verify(blob, self.design_purpose(key, rig), tag):
            if log is not None:
                log(f"  {pkl}: not signed by this machine (received from elsewhere, written "
                    "by an older version or edited); not unpickled, the design will be "
                    "recomputed")
            return None
        try:
            pickle.loads(blob)
        except Exception:  # e.g. the detector class changed since the design was stored
            return None
        return blob

    def valid_results(self, key: str) -> dict[int, dict]:
        """``{episode: row}`` of the intact result files of ``key``.

        A file that is not valid JSON, has another ``result_version``, lacks a required
        key (:data:`RESULT_REQUIRED_KEYS`), belongs to another detector or episode, or
        whose ``content_sha256`` does not match its content is named in the log and
        moved to ``quarantine/``; it then counts as missing (a run recomputes it).
        """
        out, damaged = self.checked_results(key)
        for p, problem in damaged:
            self.set_aside(p, problem, "the pair is recomputed by the next run")
        return out

    def checked_results(self, key: str) -> tuple[dict[int, dict], list[tuple[Path, str]]]:
        """The result files of ``key`` checked as :meth:`valid_results` does, read-only.

        Returns
        -------
        intact : dict
            ``{episode: row}`` of the intact result files.
        damaged : list of (Path, str)
            Every other result file and what is wrong with it (nothing is moved).
        """
        d = self.results_dir(key)
        out: dict[int, dict] = {}
        damaged: list[tuple[Path, str]] = []
        if not d.is_dir():
            return out, damaged
        for p in sorted(d.glob("*.json")):
            if not p.stem.isdigit():
                continue
            row, problem = _result_problem(p, key)
            if row is None:
                damaged.append((p, problem))
            else:
                out[int(p.stem)] = row
        return out, damaged

    def stored_result_indices(self, key: str) -> set[int]:
        """Episode indices of ``key`` that have an intact result file."""
        return set(self.valid_results(key))

    def stored_result_rigs(self, key: str, rows: dict[int, dict] | None = None
                           ) -> dict[int, int | None]:
        """``{episode index: rig}`` of the intact result files of ``key`` (``rig`` None if
        the row has none); ``rows``: those files as :meth:`valid_results` read them."""
        out: dict[int, int | None] = {}
        for k, row in (self.valid_results(key) if rows is None else rows).items():
            rig = row.get("rig")
            out[k] = int(rig) if isinstance(rig, int) and not isinstance(rig, bool) else None
        return out

    def results(self, keys: Iterable[str] | None = None,
                known: dict[str, dict[int, dict]] | None = None) -> list[dict]:
        """All intact per-episode results, in (key, episode) order (``keys``: only those).

        ``known``: ``{key: {episode: row}}`` of keys whose intact files the caller holds
        exactly as they read back (a run that has just read and written them); those
        are not read again.
        """
        root = self.root / "results"
        rows: list[dict] = []
        if not root.is_dir():
            return rows
        keys = list(keys) if keys is not None else sorted(
            p.name for p in root.iterdir() if p.is_dir())
        known = known or {}
        for key in keys:
            have = known[key] if key in known else self.valid_results(key)
            rows.extend(row for _, row in sorted(have.items()))
        return rows

    def set_aside(self, path: Path, problem: str, consequence: str) -> Path:
        """Move ``path`` below ``quarantine/`` (same relative path) and log why."""
        try:
            rel = path.relative_to(self.root)
        except ValueError:
            rel = Path(path.name)
        dest = self.quarantine_dir / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        if dest.exists():
            dest = dest.with_name(f"{dest.name}.{time.strftime('%Y%m%dT%H%M%S')}."
                                  f"{os.getpid()}")
        os.replace(path, dest)
        self.log(f"warning: {path}: {problem}; moved to {dest}; {consequence}")
        return dest

    # -- writing ---------------------------------------------------------------------
    @contextlib.contextmanager
    def lock(self, what: str = "run"):
        """Hold the run directory's lock (``OUT/.lock``).

        One process at a time writes a run directory: a second ``run`` (or
        ``leaderboard --recompute``) on the same directory fails at once with a
        ValueError naming the holder. The lock is a POSIX record lock (``lockf``): the
        kernel drops it when the process ends, however it ends (nothing stale stays),
        and forked pool workers do not inherit it (a resume right after ``kill -9``
        is not blocked by dying workers); a second lock from the same process is
        refused by a per-process registry.

        Yields
        ------
        None
            Once, for the body of the ``with`` block (the lock is held during it).
        """
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no locking
            yield
            return
        self.root.mkdir(parents=True, exist_ok=True)
        path = self.root / ".lock"
        ident = os.path.realpath(path)
        if ident in _HELD_LOCKS:
            raise ValueError(f"--out {self.root} is in use by this process "
                             f"({_HELD_LOCKS[ident]}); use another --out")
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            try:
                fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:  # EACCES or EAGAIN: held by another process
                holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "unknown"
                raise ValueError(
                    f"--out {self.root} is in use by another process ({holder}); wait until "
                    "it has finished, or use another --out") from None
            os.ftruncate(fd, 0)
            _HELD_LOCKS[ident] = (f"pid {os.getpid()} {what} since "
                                  f"{time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}")
            os.pwrite(fd, (_HELD_LOCKS[ident] + "\n").encode(), 0)
            try:
                yield
            finally:
                del _HELD_LOCKS[ident]
        finally:
            os.close(fd)  # releases the lock

    def remove_stale_tmp(self) -> None:
        """Delete temporary files of atomic writes interrupted by a crash (never read)."""
        for sub in ("results", "designs", "examples"):
            d = self.root / sub
            if d.is_dir():
                for p in d.rglob(".*.tmp"):
                    _unlink_quietly(p)
        for p in self.root.glob(".*.tmp"):
            _unlink_quietly(p)

    def update_manifest(self, suite: Suite, det_entries: list[dict],
                        log: Callable[[str], None] | None = None) -> dict:
        """Create or extend ``run.json`` with ``det_entries``; returns the manifest.

        Raises ValueError if the directory holds a run of another suite (other
        ``suite_hash``). One entry per label: a label run again with other parameters or
        other code supersedes its earlier entry (whose files stay on disk but leave the
        tables). A change of the package's code or data files (:func:`~.identity.source_hash`)
        since the run was started is logged.
        """
        from ..utils.version import __version__

        code = source_hash()
        if self.manifest_path.is_file():
            old = self.manifest()
            if old.get("source_hash") not in (None, code) and log is not None:
                log(f"warning: the rotorfdi_bench code or data files changed since "
                    f"{self.root} was started (source hash {old.get('source_hash')} -> "
                    f"{code}); stored designs and results are kept, delete the directory "
                    "for a clean run")
            if old.get("suite_hash") != suite.suite_hash:
                raise ValueError(
                    f"--out {self.root} holds a run of suite {old.get('suite')!r} version "
                    f"{old.get('suite_version')!r} (hash {old.get('suite_hash')}), not of "
                    f"{suite.name!r} {suite.version!r} (hash {suite.suite_hash}); use another "
                    "--out")
            detectors = list(old.get("detectors", []))
        else:
            old = {}
            detectors = []
        new_labels = {d["label"] for d in det_entries}
        new_keys = {d["key"] for d in det_entries}
        detectors = [d for d in detectors if d["label"] not in new_labels or d["key"] in new_keys]
        known = {d["key"] for d in detectors}
        for d in det_entries:
            if d["key"] not in known:
                detectors.append(d)
                known.add(d["key"])
        manifest = {
            "format": RESULT_VERSION,
            "suite": suite.name,
            "suite_version": suite.version,
            "suite_hash": suite.suite_hash,
            "suite_path": suite.path,
            "suite_data": suite.to_dict(),
            "detectors": detectors,
            "package_version": old.get("package_version", __version__),
            "source_hash": old.get("source_hash", code),
            "created_utc": old.get("created_utc",
                                   time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())),
        }
        if manifest != old:
            write_json(self.manifest_path, manifest)
        return manifest


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _read_json_object(path: Path) -> dict | None:
    """The JSON object in ``path``; None if it is unreadable or not an object."""
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _unlink_quietly(p: Path) -> None:
    try:
        p.unlink()
    except OSError:
        pass


def load_manifest(out_dir: str | os.PathLike) -> dict:
    """``run.json`` of a run directory (ValueError if it is not one)."""
    return RunDir(out_dir).manifest()


def load_results(out_dir: str | os.PathLike, keys: Iterable[str] | None = None) -> list[dict]:
    """All persisted per-episode results (``results/<key>/*.json``), in (key, episode) order."""
    return RunDir(out_dir).results(keys)
