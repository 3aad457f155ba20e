"""utils.jsonio: the one JSON default hook, the best-effort sanitiser, canonical JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rotorfdi_bench.utils.jsonio import (
    MAX_INLINE_ARRAY_SIZE,
    canonical_json,
    json_default,
    json_safe,
    write_json,
)


def test_json_default_converts_numpy_complex_sets_paths():
    data = {"i": np.int64(3), "f": np.float32(0.5), "b": np.bool_(True),
            "a": np.arange(3), "c": 1 + 2j, "ca": np.array([1j]), "s": {3, 1, 2},
            "p": Path("x") / "y"}
    back = json.loads(json.dumps(data, default=json_default))
    assert back == {"i": 3, "f": 0.5, "b": True, "a": [0, 1, 2], "c": [1.0, 2.0],
                    "ca": [[0.0, 1.0]], "s": [1, 2, 3], "p": str(Path("x") / "y")}


def test_json_default_refuses_unknown_types():
    with pytest.raises(TypeError, match="object"):
        json.dumps({"x": object()}, default=json_default)


def test_json_safe_never_raises_and_marks_what_it_could_not_store():
    class Thing:
        def __repr__(self):
            return "<thing>"

    big = np.zeros(MAX_INLINE_ARRAY_SIZE + 1)
    out = json_safe({1: [np.float64(np.inf), math.nan, 2.5], "t": Thing(), "big": big,
                     "small": np.array([1.0, 2.0]), "z": np.complex128(1 - 1j)})
    assert out == {"1": ["inf", "nan", 2.5], "t": "<thing>",
                   "big": f"<array shape {big.shape}>", "small": [1.0, 2.0], "z": [1.0, -1.0]}
    json.dumps(out, allow_nan=False)  # strict JSON: no NaN/Infinity tokens left


def test_json_safe_depth_limit_stops_self_reference():
    a: list = []
    a.append(a)
    out = json_safe(a)
    json.dumps(out)  # finite nesting


def test_canonical_json_is_order_independent_and_compact():
    assert canonical_json({"b": 1, "a": [np.int32(2)]}) == '{"a":[2],"b":1}'
    assert canonical_json({"a": 1, "b": 2}) == canonical_json({"b": 2, "a": 1})


def test_write_json_round_trip(tmp_path):
    p = tmp_path / "sub" / "x.json"
    write_json(p, {"k": np.arange(2), "o": object})
    back = json.loads(p.read_text())
    assert back["k"] == [0, 1] and back["o"].startswith("<class")
    assert p.read_text().endswith("\n")
    assert not list(p.parent.glob(".*.tmp"))


def test_atomic_writes_fill_one_temporary_file_and_leave_nothing_on_failure(tmp_path):
    """write_temporary (used by atomic_write_bytes and resultio.write_files_atomically):
    the temporary file sits next to the target, holds all the data (several os.write
    calls), gets the umask's mode, and is removed when the write or the rename fails."""
    import os

    from rotorfdi_bench.utils.jsonio import atomic_write_bytes, write_temporary

    data = bytes(range(256)) * 40000
    target = tmp_path / "sub" / "x.bin"
    fd, tmp = write_temporary(target, data)
    os.close(fd)
    assert tmp.parent == target.parent and tmp.name.startswith(".x.bin.")
    assert tmp.name.endswith(".tmp") and tmp.read_bytes() == data
    umask = os.umask(0)
    os.umask(umask)
    assert tmp.stat().st_mode & 0o777 == 0o666 & ~umask
    tmp.unlink()
    with pytest.raises(TypeError):
        write_temporary(target, object())  # not bytes: nothing written, nothing left
    atomic_write_bytes(target, data)
    assert target.read_bytes() == data
    (tmp_path / "sub" / "d").mkdir()  # a directory where the file is to go: rename fails
    with pytest.raises(OSError):
        atomic_write_bytes(tmp_path / "sub" / "d", b"x")
    assert sorted(p.name for p in (tmp_path / "sub").iterdir()) == ["d", "x.bin"]
