"""``generate --format parquet``: one checked table per episode set, equal to the NPZ files."""

from __future__ import annotations

import csv
import json
import os
import sys

import numpy as np
import pandas as pd
import pytest

from rotorfdi_bench.cli.data import generate
from rotorfdi_bench.cli.main import main
from rotorfdi_bench.episodes.assembly import make_episode
from rotorfdi_bench.episodes.recording import Recording
from rotorfdi_bench.episodes.tables import (
    PARQUET_EXTRA,
    TABLE_FILE,
    TABLE_MANIFEST_FILE,
    MissingExtraError,
    read_episode_recordings,
    read_episode_table,
)
from rotorfdi_bench.utils.integrity import sha256_hex

try:
    import pyarrow  # noqa: F401

    HAVE_PYARROW = True
except ImportError:  # pragma: no cover - the CI installs the parquet extra
    HAVE_PYARROW = False
# CI installs every extra and sets ROTORFDI_REQUIRE_EXTRAS=1: there a missing pyarrow fails
needs_pyarrow = pytest.mark.skipif(
    not HAVE_PYARROW and os.environ.get("ROTORFDI_REQUIRE_EXTRAS") != "1",
    reason=f"pyarrow not installed ({PARQUET_EXTRA})")

SEEDS = [11, 12, 13]  # quick suite: episodes with and without a fault


def _index(path):
    with open(path / "index.csv", newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("tables")
    assert main(["generate", "--scenario", "quick", "--episodes", "3", "--seed", "11",
                 "--out", str(root / "npz")]) == 0
    if HAVE_PYARROW or os.environ.get("ROTORFDI_REQUIRE_EXTRAS") == "1":
        assert main(["generate", "--scenario", "quick", "--episodes", "3", "--seed", "11",
                     "--out", str(root / "pq"), "--format", "parquet", "--batch-size",
                     "2"]) == 0
    return root / "npz", root / "pq"


@needs_pyarrow
def test_parquet_recordings_equal_the_npz_files_and_the_simulator(datasets):
    npz, pq = datasets
    assert sorted(p.name for p in pq.iterdir()) == sorted(
        ["index.csv", "scenario.json", TABLE_FILE, TABLE_MANIFEST_FILE])
    recs = read_episode_recordings(pq)
    assert [r.meta["seed"] for r in recs] == SEEDS
    assert any(r.truth.is_faulty for r in recs) and not all(r.truth.is_faulty for r in recs)
    for seed, rec in zip(SEEDS, recs, strict=True):
        ref = Recording.load_npz(npz / f"episode-{seed}.npz")
        sim = make_episode("quick", seed)
        for name in ("y", "speed_rad_s", "angle_rad", "u"):
            np.testing.assert_array_equal(getattr(rec, name), getattr(ref, name))
            np.testing.assert_array_equal(getattr(rec, name), getattr(sim, name))
        np.testing.assert_array_equal(rec.truth.fault_active, sim.truth.fault_active)
        assert rec.truth.fault_type == sim.truth.fault_type
        assert rec.truth.params == ref.truth.params and rec.meta == ref.meta
        assert rec.truth.onset_s == sim.truth.onset_s or np.isnan(sim.truth.onset_s)
    # the index is the NPZ one but for the file column
    a, b = _index(npz), _index(pq)
    assert {r["file"] for r in b} == {TABLE_FILE}
    assert [dict(r, file="") for r in a] == [dict(r, file="") for r in b]


@needs_pyarrow
def test_table_columns_labels_and_pandas_reader(datasets):
    _, pq = datasets
    df = read_episode_table(pq)
    assert list(df.columns) == ["seed", "t_s", "s1_m", "s2_m", "s3_m", "s4_m", "speed_rad_s",
                                "angle_rad", "u0_V", "u1_V", "fault_active", "fault_type"]
    assert df["fault_active"].dtype == bool
    plain = pd.read_parquet(pq / TABLE_FILE)  # pandas' own reader sees the same table
    pd.testing.assert_frame_equal(df, plain)
    for seed, part in df.groupby("seed"):
        sim = make_episode("quick", int(seed))
        np.testing.assert_array_equal(part["fault_active"], sim.truth.fault_active)
        assert set(part["fault_type"]) == {sim.truth.fault_type}
        np.testing.assert_allclose(part["t_s"], sim.t_s, rtol=0, atol=0)
    assert df.attrs["sample_rate_hz"] == 10_000.0


@needs_pyarrow
def test_damaged_or_foreign_tables_are_refused(datasets, tmp_path):
    import shutil

    import pyarrow as pa
    import pyarrow.parquet as pq

    d = shutil.copytree(datasets[1], tmp_path / "d")
    data = bytearray((d / TABLE_FILE).read_bytes())
    data[len(data) // 2] ^= 0xFF
    (d / TABLE_FILE).write_bytes(bytes(data))
    with pytest.raises(ValueError, match="content hash mismatch"):
        read_episode_table(d)
    # a well-formed Parquet file with a valid hash but other columns
    table = pq.read_table(datasets[1] / TABLE_FILE).append_column(
        "extra", pa.array(np.zeros(len(SEEDS) * 6000)))
    meta = pq.ParquetFile(datasets[1] / TABLE_FILE).metadata.metadata
    pq.write_table(table.replace_schema_metadata(meta), d / TABLE_FILE)
    man = json.loads((d / TABLE_MANIFEST_FILE).read_text())
    man["sha256"] = sha256_hex((d / TABLE_FILE).read_bytes())
    (d / TABLE_MANIFEST_FILE).write_text(json.dumps(man))
    with pytest.raises(ValueError, match="are not the episode-table columns"):
        read_episode_table(d)
    (d / TABLE_MANIFEST_FILE).unlink()
    with pytest.raises(ValueError, match="no readable episode-table manifest"):
        read_episode_table(d)


@needs_pyarrow
def test_complete_table_is_kept_on_resume_and_rewritten_for_other_seeds(datasets, tmp_path):
    import shutil

    d = shutil.copytree(datasets[1], tmp_path / "d")
    before = (d / TABLE_FILE).read_bytes()
    generate("quick", 3, 11, d, fmt="parquet")
    assert (d / TABLE_FILE).read_bytes() == before  # nothing simulated again
    generate("quick", 2, 11, d, fmt="parquet")
    assert [r.meta["seed"] for r in read_episode_recordings(d)] == [11, 12]


def test_missing_pyarrow_names_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow -> ImportError
    with pytest.raises(MissingExtraError, match=r'pip install "rotorfdi-bench\[parquet\]"'):
        generate("quick", 1, 0, tmp_path / "a", fmt="parquet")
    assert not (tmp_path / "a" / "index.csv").exists()
    assert main(["generate", "--scenario", "quick", "--episodes", "1", "--out",
                 str(tmp_path / "b"), "--format", "parquet"]) == 2
    err = capsys.readouterr().err
    assert 'pip install "rotorfdi-bench[parquet]"' in err and len(err.strip().splitlines()) == 1
    assert isinstance(MissingExtraError("x"), ImportError)
