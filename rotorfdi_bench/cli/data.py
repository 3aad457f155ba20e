"""``rotorfdi-bench generate``: export labelled episodes for offline and data-driven detectors.

``rotorfdi-bench generate --scenario NAME --episodes N --seed S --out DIR`` writes

* ``DIR/episode-<seed>.npz`` for the seeds S, S+1, ..., S+N-1
  (:meth:`Recording.save_npz`: signals, sample rate, sensor names, meta and the
  ground truth; load with :meth:`Recording.load_npz`);
* ``DIR/index.csv``: one row per episode with ``file, seed, scenario,
  fault_type, onset_s, magnitude, magnitude_unit, ramp_s, fault_params,
  speed_profile, speed_start_rad_s, speed_end_rad_s, duration_s,
  sample_rate_hz, n_sensors`` (onset_s empty for fault-free episodes);
* ``DIR/scenario.json``: the scenario (:meth:`Scenario.to_dict`).

With ``--format parquet`` the episodes go into one table instead of the NPZ files:
``DIR/episodes.parquet`` (one row per sample: seed, t_s, signals with units in the
column names, label columns fault_active and fault_type) and its manifest
``DIR/episodes.parquet.json`` (content hash); see
:mod:`rotorfdi_bench.episodes.tables`. It needs the optional extra:
``pip install "rotorfdi-bench[parquet]"``.

NAME is a suite (a built-in one, whose ``[scenario]`` table is the built-in
scenario NAME, or a user suite of ``$ROTORFDI_BENCH_SUITES``) or a TOML file with a
``[scenario]`` table (read by the suites loader). Every file is written atomically. An
interrupted run resumes: episode files already present are kept (they are
complete, being written atomically) unless ``--overwrite``; the index is
rebuilt from all episode files at the end.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

from .options import add_command
from .paths import output_dir

__all__ = ["register", "generate", "INDEX_COLUMNS", "FORMATS"]

#: Output formats of ``--format``: one NPZ file per episode, or one Parquet table.
FORMATS = ("npz", "parquet")

INDEX_COLUMNS = (
    "file",
    "seed",
    "scenario",
    "fault_type",
    "onset_s",
    "magnitude",
    "magnitude_unit",
    "ramp_s",
    "fault_params",
    "speed_profile",
    "speed_start_rad_s",
    "speed_end_rad_s",
    "duration_s",
    "sample_rate_hz",
    "n_sensors",
)


def _load_scenario(name: str):
    """The scenario of ``--scenario``: a suite name or a TOML file with a ``[scenario]`` table."""
    from ..episodes.scenario import Scenario
    from ..harness.suites import load_scenario_table

    try:
        return Scenario.from_dict(load_scenario_table(name))
    except ValueError as exc:
        raise ValueError(f"--scenario {name!r}: {exc}") from exc


def _row(path: Path, rec) -> dict:
    tr = rec.truth
    params = {k: v for k, v in tr.params.items() if k not in ("unit", "ramp_s")}
    return {
        "file": path.name,
        "seed": rec.meta.get("seed"),
        "scenario": rec.meta.get("scenario"),
        "fault_type": tr.fault_type,
        "onset_s": "" if math.isnan(tr.onset_s) else repr(float(tr.onset_s)),
        "magnitude": repr(float(tr.magnitude)),
        "magnitude_unit": tr.params.get("unit", ""),
        "ramp_s": repr(float(tr.params.get("ramp_s", 0.0))),
        "fault_params": json.dumps(params, sort_keys=True),
        "speed_profile": rec.meta.get("speed_profile"),
        "speed_start_rad_s": repr(float(rec.speed_rad_s[0])),
        "speed_end_rad_s": repr(float(rec.speed_rad_s[-1])),
        "duration_s": repr(rec.duration_s),
        "sample_rate_hz": repr(float(rec.sample_rate_hz)),
        "n_sensors": rec.n_sensors,
    }


def generate(
    scenario,
    n_episodes: int,
    seed: int,
    out_dir: str | os.PathLike,
    batch_size: int = 16,
    overwrite: bool = False,
    progress: bool = False,
    fmt: str = "npz",
) -> Path:
    """Write episodes ``seed .. seed + n_episodes - 1`` and the index; return the index path.

    ``fmt`` is one of :data:`FORMATS` (``--format``).
    """
    from ..episodes.assembly import make_episodes
    from ..episodes.recording import Recording
    from ..episodes.scenario import get_scenario
    from ..utils.jsonio import atomic_write_bytes
    from ..utils.validation import check_choice, check_int

    scenario = get_scenario(scenario)
    check_int("--episodes", n_episodes, 1)
    check_int("--seed", seed, 0)
    check_int("--batch-size", batch_size, 1)
    check_choice("--format", fmt, FORMATS)
    if fmt == "parquet":
        from ..episodes.tables import require_pyarrow

        require_pyarrow()  # before any simulation
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    scenario_json = (json.dumps(scenario.to_dict(), indent=2, sort_keys=True) + "\n").encode()
    previous = out / "scenario.json"
    if not overwrite and previous.exists() and previous.read_bytes() != scenario_json:
        raise ValueError(
            f"--out {out} holds episodes of another scenario (see {previous}); "
            "use a new directory or --overwrite"
        )
    seeds = list(range(int(seed), int(seed) + int(n_episodes)))
    paths = {s: out / f"episode-{s}.npz" for s in seeds}
    # scenario.json first: a resumed run can then tell whose episodes are in the directory
    atomic_write_bytes(previous, scenario_json)
    if fmt == "parquet":
        rows = _generate_table(scenario, seeds, out, batch_size, overwrite, progress)
    else:
        todo = [s for s in seeds if overwrite or not paths[s].exists()]
        bar = _progress_bar(len(todo), progress)
        for i in range(0, len(todo), batch_size):
            chunk = todo[i : i + batch_size]
            for s, rec in zip(chunk, make_episodes(scenario, chunk), strict=True):
                rec.save_npz(paths[s])
            if bar is not None:
                bar.update(len(chunk))
        if bar is not None:
            bar.close()
        rows = [_row(paths[s], Recording.load_npz(paths[s])) for s in seeds]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=INDEX_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    index = out / "index.csv"
    atomic_write_bytes(index, buf.getvalue().encode())
    return index


def _progress_bar(total: int, progress: bool):
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="episode", desc="generate")


def _generate_table(scenario, seeds: list[int], out: Path, batch_size: int, overwrite: bool,
                    progress: bool) -> list[dict]:
    """``--format parquet``: all episodes in one table; the index rows."""
    from ..episodes.assembly import make_episodes
    from ..episodes.tables import TABLE_FILE, EpisodeTableWriter, read_episode_recordings

    path = out / TABLE_FILE
    if not overwrite and path.exists():
        try:  # a complete table of exactly these seeds is kept (like the NPZ files)
            recs = read_episode_recordings(out)
        except ValueError:
            recs = []
        if [r.meta.get("seed") for r in recs] == seeds:
            return [_row(path, rec) for rec in recs]
    rows = []
    bar = _progress_bar(len(seeds), progress)
    with EpisodeTableWriter(out) as writer:
        for i in range(0, len(seeds), batch_size):
            chunk = seeds[i : i + batch_size]
            recs = make_episodes(scenario, chunk)
            writer.write(zip(chunk, recs, strict=True))
            rows.extend(_row(path, rec) for rec in recs)
            if bar is not None:
                bar.update(len(chunk))
    if bar is not None:
        bar.close()
    return rows


def _cmd_generate(args) -> int:
    scenario = _load_scenario(args.scenario)
    index = generate(
        scenario,
        args.episodes,
        args.seed,
        args.out,
        batch_size=args.batch_size,
        overwrite=args.overwrite,
        progress=args.progress,
        fmt=args.format,
    )
    print(f"wrote {args.episodes} episodes of scenario {scenario.name!r} and {index}")
    return 0


def register(subparsers) -> None:
    """Add ``generate`` to the ``rotorfdi-bench`` command line."""
    p = add_command(subparsers, "generate", "export labelled episodes (NPZ or Parquet + index CSV)",
                    __doc__.split("\n\n", 1)[1], _cmd_generate, raw=True)
    p.add_argument(
        "--scenario",
        required=True,
        help="suite name (its [scenario] table) or TOML file with a [scenario] table",
    )
    p.add_argument("--episodes", type=int, required=True, help="number of episodes N (>= 1)")
    p.add_argument("--seed", type=int, default=0, help="first episode seed S (default 0)")
    p.add_argument("--out", required=True, type=output_dir, help="output directory")
    p.add_argument(
        "--batch-size",
        type=int,
        default=16,
        help="episodes simulated per batched call (default 16)",
    )
    p.add_argument(
        "--format",
        choices=FORMATS,
        default="npz",
        help="npz: one file per episode (default); parquet: one table of all episodes "
        '(needs pip install "rotorfdi-bench[parquet]")',
    )
    p.add_argument("--overwrite", action="store_true", help="regenerate existing episode files")
    p.add_argument("--progress", action="store_true", help="show a progress bar")
