"""Simulation throughput against scipy.signal.lsim, measured in one run on the same truth model.

Truth model: ``modal_state_space(paper_rig(8), 16)`` (32 states, 8 sensors) with
the built-in rig's initial unbalance layout. Workload: constant-speed
episodes at 10 kHz, noise-free sensor outputs (what ``lsim`` computes too).

* ``lsim``: :func:`scipy.signal.lsim` of (A(Omega), E_D, C) driven by the
  sampled unbalance signal w(t) (zero-order hold between samples, its default).
* ``single``: :func:`rotorfdi_bench.sim.integrators.simulate` of one episode (exact
  discretisation of the sinusoidal forcing, lifted recursion).
* ``batch``: :func:`rotorfdi_bench.sim.integrators.simulate_batch` of ``--batch``
  episodes at different speeds (one speed each) on the same truth model.

BLAS runs single-threaded (set before numpy is imported). Throughput is
sensor samples per second (time samples x sensors / wall time,
best of ``--repeat``). Speedups are relative to lsim. ``--json`` prints one
JSON object with ``lsim_samples_per_s``, ``single_samples_per_s``,
``batch_samples_per_s``, ``batch_size``, ``single_speedup``, ``batch_speedup``
(plus ``n_samples``, ``n_states``, ``n_sensors``), and the same speedups from the
process CPU times (``single_speedup_cpu``, ``batch_speedup_cpu``: best of
``--repeat`` as well; on a shared machine the wall times of the long lsim and batch
runs contain other processes' time, the CPU times do not), and
``load_average_1min``. Targets (issue 14): batch_speedup >= 100, single_speedup >= 60.

Episode generation (the simulator as the runner and the environments use it):
``episode_ms_exact`` and ``episode_ms_fast`` are the CPU time per ``paper-8sensor``
episode (1 s, 10 kHz, 8 sensors: truth model of the varied rig, simulation, noise,
labels) of :func:`~rotorfdi_bench.episodes.assembly.make_episodes` on ``--episodes``
seeds with the exact and the fast (perturbation-form) truth model, best of ``--repeat``
(new seeds each time, so no model is reused), after an untimed batch of the same size,
with the memory policy of the runner and the environments
(:func:`~rotorfdi_bench.utils.memory.retain_freed_memory`, reported as
``retain_freed_memory``: freed heap blocks reused, no first-touch page faults);
``episode_samples_per_s_exact`` / ``_fast`` are the sensor samples per CPU second they
give. ``--episodes 0`` skips them.
"""

from __future__ import annotations

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402

import _timing  # noqa: I001  (pins BLAS to one thread before numpy loads)
import numpy as np  # noqa: E402
import scipy.signal as ss  # noqa: E402

from rotorfdi_bench.episodes.assembly import truth_state_space  # noqa: E402
from rotorfdi_bench.episodes.sampling import rig_unbalances  # noqa: E402
from rotorfdi_bench.episodes.scenario import Scenario  # noqa: E402
from rotorfdi_bench.physics.rig import paper_rig_config  # noqa: E402
from rotorfdi_bench.sim.integrators import simulate, simulate_batch  # noqa: E402
from rotorfdi_bench.sim.profiles import ConstantSpeed  # noqa: E402
from rotorfdi_bench.sim.system import TruthSystem  # noqa: E402


def episode_times(n_episodes: int, repeat: int) -> dict:
    """CPU ms per paper-8sensor episode of make_episodes, exact and fast truth (module doc)."""
    import time

    from rotorfdi_bench.episodes.assembly import make_episodes
    from rotorfdi_bench.harness.suites import load_suite
    from rotorfdi_bench.utils.memory import retain_freed_memory

    sc = load_suite("paper-8sensor").build_scenario()
    out = {"retain_freed_memory": retain_freed_memory()}  # as run_suite and the envs do
    for tag, fast in (("exact", False), ("fast", True)):
        # families, caches, imports, and the heap warm for a batch of this size
        make_episodes(sc, range(max(4, n_episodes)), fast_truth=fast)
        best = float("inf")
        for r in range(max(1, int(repeat))):
            seeds = range(10_000 + 1000 * r, 10_000 + 1000 * r + n_episodes)
            c0 = time.process_time()
            recs = make_episodes(sc, seeds, fast_truth=fast)
            best = min(best, time.process_time() - c0)
            del recs
        ms = best / n_episodes * 1e3
        out[f"episode_ms_{tag}"] = ms
        out[f"episode_samples_per_s_{tag}"] = sc.n_samples * sc.n_sensors / (ms * 1e-3)
    return out


def run(n_samples: int = 10_000, batch: int = 256, repeat: int = 3, fs: float = 10_000.0,
        n_episodes: int = 32) -> dict:
    scenario = Scenario(n_sensors=8)
    model = truth_state_space(paper_rig_config(8), "modal16")
    E = model.unbalance_input(rig_unbalances(scenario))
    system = TruthSystem(model.A0, model.Ag, model.B, model.C, E)
    n_y = model.n_outputs
    omega = 400.0
    t = np.arange(n_samples) / fs
    w = omega**2 * np.column_stack([np.cos(omega * t), np.sin(omega * t)])
    lti = (model.A(omega), E, model.C, np.zeros((n_y, 2)))

    t_lsim, c_lsim = _timing.best_times(lambda: ss.lsim(lti, w, t), repeat)
    t_single, c_single = _timing.best_times(
        lambda: simulate(system, ConstantSpeed(omega), n_samples, fs), repeat
    )
    speeds = np.linspace(100.0, 900.0, batch)
    profiles = [ConstantSpeed(float(s)) for s in speeds]
    t_batch, c_batch = _timing.best_times(
        lambda: simulate_batch([system] * batch, profiles, n_samples, fs), repeat
    )

    episodes = episode_times(n_episodes, repeat) if n_episodes > 0 else {}
    lsim_rate = n_samples * n_y / t_lsim
    single_rate = n_samples * n_y / t_single
    batch_rate = batch * n_samples * n_y / t_batch
    return {
        "lsim_samples_per_s": lsim_rate,
        "single_samples_per_s": single_rate,
        "batch_samples_per_s": batch_rate,
        "batch_size": batch,
        "single_speedup": single_rate / lsim_rate,
        "batch_speedup": batch_rate / lsim_rate,
        "single_speedup_cpu": c_lsim / c_single,
        "batch_speedup_cpu": batch * c_lsim / c_batch,
        "n_samples": n_samples,
        "n_states": model.n_states,
        "n_sensors": n_y,
        **episodes,
        "load_average_1min": os.getloadavg()[0],
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--samples", type=int, default=10_000, help="samples per episode (default 10000)"
    )
    p.add_argument(
        "--batch", type=int, default=256, help="episodes in the batch (>= 64, default 256)"
    )
    p.add_argument(
        "--repeat", type=int, default=3, help="repetitions, best time counts (default 3)"
    )
    p.add_argument(
        "--episodes", type=int, default=32,
        help="paper-8sensor episodes per make_episodes timing (0: skip; default 32)",
    )
    args = p.parse_args(argv)
    if args.batch < 64:
        p.error("--batch must be >= 64")
    if args.episodes < 0:
        p.error("--episodes must be >= 0")
    res = run(args.samples, args.batch, args.repeat, n_episodes=args.episodes)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:24s} {v:.4g}" if isinstance(v, float) else f"{k:24s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
