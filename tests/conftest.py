"""Shared fixtures: models are built once per session (they are deterministic).

Design cache: every test of a session (and every subprocess it starts) uses one cache
root, ``$ROTORFDI_BENCH_CACHE`` = :func:`shared_cache_root`, so that an MMP design
(content-keyed by the SHA-256 of all its inputs, verified again on every load) is solved
once per session and not once per test module. The root lives in pytest's cache
directory (``.pytest_cache``), so that a local re-run finds the designs of the last run;
a fresh checkout (CI) starts cold. It also keeps the tests out of the user's own cache.
Writes into it are atomic and the machine key is created first-writer-wins, so parallel
test processes (pytest-xdist) may share it. A test that must see a cold cache sets its
own ``ROTORFDI_BENCH_CACHE`` (monkeypatch restores the shared one afterwards).

Parallel runs (``pytest -n 2 --dist loadgroup --no-loadscope-reorder``, the README command):
:func:`pytest_collection_modifyitems` makes every test module one xdist work unit (its
module-scoped fixtures are built once, not once per worker), puts the modules that share a
design through the cache into one unit (the module that solves it runs first, on the same
worker, so the other loads it instead of solving it again at the same time), runs a few long
independent tests as units of their own (:data:`OWN_UNIT`) and sends the longest units first
(:data:`HEAVY_FIRST`), so that no long unit starts when the other worker is nearly done.
"""

from __future__ import annotations

import os
import shutil
import signal
from pathlib import Path

#: BLAS threads of the test processes and of the processes they start, unless set: the
#: suite's parallelism is its 2 xdist workers, and every test's matrices are small. With
#: OpenBLAS at its default (one thread per core) 2 workers on 2 cores ran 4 spinning BLAS
#: threads: the MMP threshold-sensitivity test took 127 s alone at load 5 (12 s with one
#: thread), 233 s in the full suite. Set before numpy loads OpenBLAS (matplotlib imports
#: it); tests of the thread count set their own (test_determinism, test_runner,
#: test_perturbed).
BLAS_THREADS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
for _name in BLAS_THREADS_ENV:
    os.environ.setdefault(_name, "1")

import matplotlib  # noqa: E402
import pytest  # noqa: E402

matplotlib.use("Agg")

#: Name of the shared cache root in pytest's cache directory.
SHARED_CACHE_NAME = "rotorfdi_bench_cache"

#: Test modules (paths below tests/) whose tests share a design through the session's
#: cache, by xdist group: the 8-sensor MMP design, solved cold by test_mmp's CLI test and
#: loaded by ``rotorfdi-bench reproduce``. (The determinism test's CLI runs do not load
#: the detector contract's quick MMP design: the runner fits with one BLAS thread, which
#: changes the last bits of the nominal model and so the design's cache key.)
SHARED_DESIGN_GROUPS = {
    "test_mmp.py": "mmp-8sensor",
    "test_reproduce.py": "mmp-8sensor",
}

#: Test modules that share an expensive import, by xdist group: ROSS (about 9 s to import,
#: with its numba functions) is then imported by one worker, once.
SHARED_IMPORT_GROUPS = {
    "test_ross_interop.py": "ross",
    "test_ross_rig.py": "ross",
}

#: Long tests that share nothing with their module's other tests: each is a work unit of
#: its own, so that the rest of the module can run on the other worker meanwhile. (The
#: test_runner tests share no fixture: each runs the CLI on its own suite file; as one
#: unit the module took about 350 s of one worker at load 6-7.)
OWN_UNIT = (
    "tests/test_threshold_sensitivity.py::test_threshold_insensitive_to_1e12_perturbation[mmp]",
    "tests/test_mmp.py::test_identified_model_grid_design",
    "tests/test_runner.py::test_fits_and_scoring_are_single_threaded_in_every_executor",
    "tests/test_runner.py::test_real_cli_resume_after_kill_9",
    "tests/test_runner.py::test_real_cli_run_workers_1_and_2_identical_and_truth_mapped",
    "tests/test_runner.py::test_cli_plugin_detector_by_import_path",
    "tests/hostile/test_isolation.py::test_signal_stops_the_run_without_orphaned_workers[SIGINT]",
    "tests/hostile/test_isolation.py::test_signal_stops_the_run_without_orphaned_workers[SIGTERM]",
)

#: Work units sent to the workers first, longest first (their test durations in a full run
#: with 2 workers and a cold design cache at session 10's 1dfc1a3: the docs build 39 s,
#: determinism 35 s, the 8-sensor MMP group 33 s, the threshold sensitivity 26 s (its MMP
#: test 14 s of its own), then 20 s and less). The other units follow in collection order
#: (each <= 5 s).
HEAVY_FIRST = (
    "test_docs_build.py",
    "test_determinism.py",
    "mmp-8sensor",
    "test_threshold_sensitivity.py",
    "test_fault_physics.py",
    "test_rotor_faults.py",
    "test_simulation.py",
    "test_runner.py",
    "ross",
    OWN_UNIT[0],
    "test_rotor_faults_spectra.py",
    "test_detector_contract.py",
    OWN_UNIT[4],
    "test_scenarios.py",
    OWN_UNIT[2],
    "test_isolation_directional.py",
    "hostile/test_integrity.py",
    OWN_UNIT[3],
    "hostile/test_isolation.py",
    "hostile/test_rundirs.py",
    "test_fast_residuals.py",
    "test_report.py",
    "test_rotor_faults_isolation.py",
    OWN_UNIT[1],
    "test_html_leaderboard.py",
    OWN_UNIT[6],
    "test_examples.py",
    OWN_UNIT[7],
    OWN_UNIT[5],
)


def xdist_group_of(item: pytest.Item) -> str:
    """xdist group (work unit) of a test: itself (:data:`OWN_UNIT`), else its module's
    shared-design or shared-import group, else its module (path below tests/)."""
    if item.nodeid in OWN_UNIT:
        return item.nodeid
    path = Path(str(item.path))
    module = path.name if path.parent.name == "tests" else f"{path.parent.name}/{path.name}"
    return SHARED_DESIGN_GROUPS.get(module) or SHARED_IMPORT_GROUPS.get(module, module)


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist: one work unit per module or shared-design group, longest first."""
    if not hasattr(config, "workerinput"):  # not an xdist worker: serial order unchanged
        return
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    groups = {}
    for item in items:
        groups[item.nodeid] = group = xdist_group_of(item)
        item.add_marker(pytest.mark.xdist_group(group))
    # stable: a group keeps its collection order (producer module before consumer module)
    items.sort(key=lambda item: rank.get(groups[item.nodeid], len(rank)))


#: Signals whose Python handlers every test must leave as it found them.
GUARDED_SIGNALS = tuple(getattr(signal, name) for name in
                        ("SIGINT", "SIGTERM", "SIGALRM", "SIGHUP", "SIGUSR1")
                        if hasattr(signal, name))


def ignored_signals() -> frozenset:
    """Signals the kernel ignores for this process (``SigIgn`` of /proc/self/status), as
    its children inherit them through exec; empty where /proc is missing."""
    try:
        with open("/proc/self/status") as f:
            mask = next(int(ln.split()[1], 16) for ln in f if ln.startswith("SigIgn:"))
    except (OSError, StopIteration, ValueError):
        return frozenset()
    return frozenset(k + 1 for k in range(mask.bit_length()) if mask >> k & 1)


def _signal_names(signums) -> list:
    return sorted(signal.Signals(s).name if s in signal.Signals._value2member_map_ else str(s)
                  for s in signums)


def pytest_sessionstart(session):
    """Say so (even with -q) when the session starts with SIGINT ignored: a background job
    of a non-interactive shell (``.ci/run > log &``) gets SIGINT and SIGQUIT ignored, and
    every process it starts inherits that, xdist workers included (a test starting a CLI
    that must stop on SIGINT resets it in the child: tests/hostile/test_isolation.py)."""
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None and signal.SIGINT in ignored_signals():
        reporter.write_line("conftest: SIGINT is ignored in this session (inherited from the "
                            "process that started pytest, e.g. a shell's background job)")


@pytest.fixture(autouse=True)
def _signal_dispositions_unchanged(request):
    """Every test leaves the process's signal dispositions as it found them: a test that
    leaves its worker ignoring SIGINT (or with its own handler) changes every later test
    of that xdist worker and every process they start. Restores them and fails naming
    the test."""
    handlers = {s: signal.getsignal(s) for s in GUARDED_SIGNALS}
    ignored = ignored_signals()
    yield
    changed = {s: (h, signal.getsignal(s)) for s, h in handlers.items()
               if signal.getsignal(s) is not h}
    now_ignored = ignored_signals()
    for s, (h, _) in changed.items():
        signal.signal(s, h)
    for s in (now_ignored ^ ignored) & set(GUARDED_SIGNALS):
        signal.signal(s, handlers[s])  # set below Python (sigaction): set again
    problems = [f"{signal.Signals(s).name}: {h!r} -> {now!r}" for s, (h, now) in changed.items()]
    if now_ignored != ignored:
        problems.append(f"ignored signals {_signal_names(ignored)} -> "
                        f"{_signal_names(now_ignored)}")
    if problems:
        pytest.fail(f"{request.node.nodeid} changed the signal dispositions of its process "
                    f"(restored now): {'; '.join(problems)}", pytrace=False)


def shared_cache_root(config: pytest.Config, tmp_path_factory) -> Path:
    """The session's cache root (see the module docstring)."""
    if getattr(config, "cache", None) is not None:
        return Path(config.cache.mkdir(SHARED_CACHE_NAME))
    return tmp_path_factory.getbasetemp() / SHARED_CACHE_NAME  # without the cacheprovider


@pytest.fixture(scope="session", autouse=True)
def design_cache_root(request, tmp_path_factory):
    """``$ROTORFDI_BENCH_CACHE`` of the session: one shared design cache root."""
    root = shared_cache_root(request.config, tmp_path_factory)
    root.mkdir(parents=True, exist_ok=True)
    mp = pytest.MonkeyPatch()
    mp.setenv("ROTORFDI_BENCH_CACHE", str(root))
    # no fit cache (harness/fit_cache.py) unless a test asks for it: the tests of fitting,
    # resuming and determinism fit every detector they run (tests/test_fit_cache.py
    # checks that cached fits give the same leaderboard as fresh ones)
    mp.setenv("ROTORFDI_BENCH_FIT_CACHE", "0")
    try:
        yield root
    finally:
        mp.undo()


@pytest.fixture(scope="session")
def mmp_cache_dir(design_cache_root):
    """Directory of the MMP designs in the shared root (``<root>/mmp``)."""
    return design_cache_root / "mmp"


def share_cache_entry(src: Path, dest_dir: Path) -> None:
    """Copy a cache entry written under the shared root's machine key into ``dest_dir``
    atomically (so that a concurrent reader never sees a partial file)."""
    dest_dir.mkdir(parents=True, exist_ok=True)
    tmp = dest_dir / f".{src.name}.{os.getpid()}.tmp"
    shutil.copyfile(src, tmp)
    os.replace(tmp, dest_dir / src.name)


@pytest.fixture
def cold_design_cache(tmp_path, monkeypatch, design_cache_root):
    """An empty cache root for a test that must solve a design cold (``from_cache`` is
    False), made the test's ``$ROTORFDI_BENCH_CACHE``.

    It holds a copy of the shared root's machine key, so that the MMP designs it stores
    carry tags valid in the shared root too; they are copied there afterwards, so that
    later tests load them instead of solving them again (a design is only ever stored
    after it passed its verification, and every load verifies it again).
    """
    from rotorfdi_bench.utils.integrity import KEY_FILE_NAME, machine_key

    machine_key()  # creates the shared root's key if this is the first use
    root = tmp_path / "cold-cache"
    root.mkdir()
    shutil.copy2(design_cache_root / KEY_FILE_NAME, root / KEY_FILE_NAME)  # mode 0600 kept
    monkeypatch.setenv("ROTORFDI_BENCH_CACHE", str(root))
    yield root
    for entry in sorted((root / "mmp").glob("*.npz")):
        share_cache_entry(entry, design_cache_root / "mmp")


@pytest.fixture(scope="session")
def rig4():
    from rotorfdi_bench.physics.rig import paper_rig

    return paper_rig(4)


@pytest.fixture(scope="session")
def rig8():
    from rotorfdi_bench.physics.rig import paper_rig

    return paper_rig(8)
