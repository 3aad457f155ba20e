"""Episode sets as one Parquet table (``rotorfdi-bench generate --format parquet``).

An episode set (the episodes of one ``generate`` call) is one table, one row per sample:

``seed`` (int64), ``t_s`` (float64, s from the episode start), the signal columns of
:meth:`Recording.signal_columns <rotorfdi_bench.episodes.recording.Recording.signal_columns>`
(``<sensor>_m`` in m, ``speed_rad_s`` in rad/s, ``angle_rad`` in rad, ``u<j>_V`` in V;
float64) and the label columns ``fault_active`` (bool) and ``fault_type`` (string, the
episode's fault type on every row). Rows are grouped by episode, in seed order. The
file's key-value metadata (key :data:`METADATA_KEY`) holds the sample rate in Hz, the sensor
names and per episode its seed, sample count, scalar labels (onset in s, magnitude,
parameters) and provenance, so :func:`read_episode_recordings` rebuilds the
:class:`~rotorfdi_bench.episodes.recording.Recording` objects exactly.

Files: ``episodes.parquet`` (:data:`TABLE_FILE`, zstd-compressed with byte-stream split
float columns, one row group per batch) and ``episodes.parquet.json``
(:data:`TABLE_MANIFEST_FILE`: format version, number of episodes and rows, and the
SHA-256 of the Parquet file's bytes), both written
atomically, the manifest last. Data never runs code: the readers check the manifest,
the content hash (a damaged or edited file is refused), the exact column names and
types and the row layout before anything is converted; Parquet itself holds no code.

pyarrow is the optional extra ``parquet`` (:data:`PARQUET_EXTRA`): the NPZ format needs
nothing beyond numpy, and pyarrow is a large install that the simulator, the
environments and the detectors never use.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..utils.integrity import sha256_hex
from ..utils.jsonio import atomic_write_bytes, json_default
from .recording import Recording

__all__ = ["TABLE_FILE", "TABLE_MANIFEST_FILE", "FORMAT_VERSION", "METADATA_KEY",
           "PARQUET_EXTRA", "MissingExtraError", "require_pyarrow", "table_schema",
           "EpisodeTableWriter", "read_episode_table", "read_episode_recordings"]

TABLE_FILE = "episodes.parquet"
TABLE_MANIFEST_FILE = "episodes.parquet.json"
#: Version of the table layout (bump on incompatible change).
FORMAT_VERSION = 1
#: Key of the package's entry in the Parquet schema metadata.
METADATA_KEY = "rotorfdi_bench.episodes"
#: How to install the optional dependency.
PARQUET_EXTRA = 'pip install "rotorfdi-bench[parquet]"'
_FORMAT_NAME = "rotorfdi-bench episode table"


class MissingExtraError(ImportError, ValueError):
    """An optional dependency is not installed (a ValueError too: one-line CLI error)."""


def require_pyarrow():
    """``(pyarrow, pyarrow.parquet)``, or :class:`MissingExtraError` naming the extra."""
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError as exc:
        raise MissingExtraError(
            f"the Parquet format needs pyarrow, which is not installed; install the "
            f"optional extra: {PARQUET_EXTRA}") from exc
    return pyarrow, pyarrow.parquet


def table_schema(sensor_names: Iterable[str], n_inputs: int, metadata: dict | None = None):
    """The pyarrow schema of an episode table (module docstring), with ``metadata``."""
    pa, _ = require_pyarrow()
    probe = Recording(1.0, np.zeros((1, len(tuple(sensor_names)))), [0.0], [0.0],
                      np.zeros((1, int(n_inputs))), tuple(sensor_names))
    fields = [pa.field("seed", pa.int64()), pa.field("t_s", pa.float64())]
    fields += [pa.field(c, pa.float64()) for c in probe.signal_columns()]
    fields += [pa.field("fault_active", pa.bool_()), pa.field("fault_type", pa.string())]
    meta = None if metadata is None else {METADATA_KEY: json.dumps(metadata,
                                                                   default=json_default)}
    return pa.schema(fields, metadata=meta)


def _episode_info(seed: int, rec: Recording) -> dict:
    if rec.truth is None:
        raise ValueError(f"episode {seed}: a table episode needs its ground truth")
    truth = rec.to_pandas().attrs["truth"]
    return {"seed": int(seed), "n_samples": rec.n_samples, "truth": truth,
            "meta": json.loads(json.dumps(rec.meta, default=json_default))}


class EpisodeTableWriter:
    """Write ``(seed, Recording)`` batches into one table, atomically (a context manager).

    The table appears only when the writer closes without an exception; until then it
    is a hidden temporary file that is deleted on failure.

    Parameters
    ----------
    out_dir : path
        Directory of :data:`TABLE_FILE` and :data:`TABLE_MANIFEST_FILE`.
    compression : str
        Parquet codec (default ``"zstd"``).
    """

    def __init__(self, out_dir: str | os.PathLike, compression: str = "zstd"):
        self.out_dir = Path(out_dir)
        self.compression = compression
        self._tmp = self.out_dir / f".{TABLE_FILE}.{secrets.token_hex(8)}.tmp"
        self._writer = None
        self._layout: tuple | None = None
        self._episodes: list[dict] = []
        self._n_rows = 0

    def __enter__(self) -> EpisodeTableWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self._abort()

    def write(self, batch: Iterable[tuple[int, Recording]]) -> None:
        """Append one row group with the episodes of ``batch`` (seed order kept)."""
        pa, pq = require_pyarrow()
        batch = list(batch)
        if not batch:
            return
        for seed, rec in batch:
            layout = (float(rec.sample_rate_hz), rec.sensor_names, rec.u.shape[1])
            if self._layout is None:
                self._layout = layout
            elif layout != self._layout:
                raise ValueError(f"episode {seed}: sample rate, sensors or inputs {layout} "
                                 f"differ from the table's {self._layout}")
            self._episodes.append(_episode_info(seed, rec))
        schema = table_schema(self._layout[1], self._layout[2])
        frames = [rec.to_pandas().reset_index() for _, rec in batch]
        columns = {"seed": np.concatenate([np.full(r.n_samples, s, dtype=np.int64)
                                           for s, r in batch])}
        for name in schema.names[1:]:
            columns[name] = np.concatenate([f[name].to_numpy() for f in frames])
        table = pa.Table.from_pydict(columns, schema=schema)
        if self._writer is None:
            floats = [f.name for f in schema if f.type == pa.float64()]
            # byte-stream split + zstd: the float columns shrink to about 60 % of plain zstd
            self._writer = pq.ParquetWriter(self._tmp, schema, compression=self.compression,
                                            use_byte_stream_split=floats,
                                            use_dictionary=["seed", "fault_type"])
        self._writer.write_table(table)
        self._n_rows += table.num_rows

    def close(self) -> Path:
        """Finish the file, move it in place, write the manifest; returns the table path."""
        if self._writer is None:
            raise ValueError("an episode table needs at least one episode")
        fs, names, n_inputs = self._layout
        self._writer.add_key_value_metadata({METADATA_KEY: json.dumps(
            {"format_version": FORMAT_VERSION, "sample_rate_hz": fs,
             "sensor_names": list(names), "n_inputs": n_inputs, "episodes": self._episodes},
            default=json_default)})
        self._writer.close()
        self._writer = None
        path = self.out_dir / TABLE_FILE
        os.replace(self._tmp, path)
        manifest = {"format": _FORMAT_NAME, "format_version": FORMAT_VERSION,
                    "file": TABLE_FILE, "n_episodes": len(self._episodes),
                    "n_rows": self._n_rows, "sha256": sha256_hex(path.read_bytes())}
        atomic_write_bytes(self.out_dir / TABLE_MANIFEST_FILE,
                           (json.dumps(manifest, indent=2) + "\n").encode())
        return path

    def _abort(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        self._tmp.unlink(missing_ok=True)


def _checked_table(out_dir: str | os.PathLike):
    """The verified pyarrow table of ``out_dir`` and its metadata (module docstring)."""
    pa, pq = require_pyarrow()
    out = Path(out_dir)
    man_path, path = out / TABLE_MANIFEST_FILE, out / TABLE_FILE
    try:
        manifest = json.loads(man_path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"{man_path}: no readable episode-table manifest ({exc})") from exc
    if not isinstance(manifest, dict) or manifest.get("format") != _FORMAT_NAME or \
            manifest.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{man_path}: not a {_FORMAT_NAME} of format version "
                         f"{FORMAT_VERSION}")
    data = path.read_bytes()
    if sha256_hex(data) != manifest.get("sha256"):
        raise ValueError(f"{path}: content hash mismatch with {man_path.name} (edited, "
                         "damaged or from an interrupted run); generate it again")
    parquet = pq.ParquetFile(pa.BufferReader(data))
    table = parquet.read()
    try:  # the file's key-value metadata (written when the writer closes)
        meta = json.loads((parquet.metadata.metadata or {})[METADATA_KEY.encode()])
        expected = table_schema(meta["sensor_names"], meta["n_inputs"])
        fs = float(meta["sample_rate_hz"])
        episodes = list(meta["episodes"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: schema metadata {METADATA_KEY!r} missing or damaged "
                         f"({exc!r})") from exc
    if not table.schema.remove_metadata().equals(expected):
        raise ValueError(f"{path}: columns {table.schema.names} with types "
                         f"{[str(t) for t in table.schema.types]} are not the episode-table "
                         f"columns {expected.names}")
    _check_layout(path, table, episodes, fs)
    return table, meta


def _check_layout(path: Path, table, episodes: list[dict], fs: float) -> None:
    """Rows grouped by episode as the metadata says, sample times ``k / fs``."""
    counts = [int(e["n_samples"]) for e in episodes]
    if sum(counts) != table.num_rows:
        raise ValueError(f"{path}: {table.num_rows} rows, the metadata counts {sum(counts)}")
    seeds = table.column("seed").to_numpy()
    t = table.column("t_s").to_numpy()
    expected_seeds = np.repeat([int(e["seed"]) for e in episodes], counts)
    expected_t = np.concatenate([np.arange(n) / fs for n in counts]) if counts else t
    if not (np.array_equal(seeds, expected_seeds) and np.array_equal(t, expected_t)):
        raise ValueError(f"{path}: rows are not the episodes {[e['seed'] for e in episodes]} "
                         f"sample by sample (t_s = k / {fs} s)")


def read_episode_table(out_dir: str | os.PathLike):
    """The verified episode table of ``out_dir`` as a pandas DataFrame.

    Returns
    -------
    DataFrame
        One row per sample with the columns of the module docstring (``seed`` and
        ``t_s`` in s as columns, as :func:`pandas.read_parquet` gives them);
        ``attrs`` holds ``sample_rate_hz`` (Hz), ``sensor_names`` and ``episodes``
        (per episode: seed, n_samples, truth, meta).

    Raises
    ------
    ValueError
        Missing or foreign manifest, content hash mismatch, other columns or types,
        rows not laid out as the metadata says. :class:`MissingExtraError` without
        pyarrow.
    """
    table, meta = _checked_table(out_dir)
    df = table.to_pandas()
    df.attrs = {"sample_rate_hz": float(meta["sample_rate_hz"]),
                "sensor_names": list(meta["sensor_names"]), "episodes": meta["episodes"]}
    return df


def read_episode_recordings(out_dir: str | os.PathLike) -> list[Recording]:
    """The episodes of the verified table of ``out_dir`` as recordings, in seed order."""
    df = read_episode_table(out_dir)
    fs, names = df.attrs["sample_rate_hz"], tuple(df.attrs["sensor_names"])
    out, start = [], 0
    for info in df.attrs["episodes"]:
        part = df.iloc[start:start + int(info["n_samples"])].set_index("t_s")
        start += int(info["n_samples"])
        part.attrs = {"sample_rate_hz": fs, "sensor_names": names, "truth": info["truth"],
                      "meta": info["meta"]}
        rec = Recording.from_pandas(part.drop(columns="seed"))
        if set(part["fault_type"]) != {rec.truth.fault_type}:
            raise ValueError(f"episode {info['seed']}: fault_type column differs from its "
                             f"truth {rec.truth.fault_type!r}")
        out.append(rec)
    return out

