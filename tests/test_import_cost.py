"""Start-up cost: the heavy scipy subpackages are imported where they are used, not by
every process of a run (each worker, the CLI, an RL process with the environment).

Importing scipy.signal cost 1.2 s (it imports scipy.stats), scipy.integrate 0.7 s and
scipy.interpolate 0.4 s on the 2-core machine; they serve the sensor low-pass, the signal
detector's fit and the subspace isolator's filters, the crack's stiffness loss, and ROSS
speed tables. A module-level import of any of them would put that back into every
process; the second test checks that the lazy imports still deliver them.
"""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("scipy.signal", "scipy.stats", "scipy.integrate", "scipy.interpolate")


def _imported_after(code: str) -> list[str]:
    probe = (f"import sys, json; {code}; "
             f"print(json.dumps([m for m in {list(HEAVY)!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", probe], check=True, capture_output=True,
                         text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_env_runner_and_episodes_do_not_import_the_heavy_scipy_subpackages():
    code = ("import gymnasium as gym, rotorfdi_bench.harness.runner, "
            "rotorfdi_bench.detectors.registry, rotorfdi_bench.cli.main; "
            "env = gym.make('rotorfdi_bench:RotorFDI-v0', scenario='quick'); "
            "env.reset(seed=0); env.step(0)")
    assert _imported_after(code) == []


def test_the_users_of_the_heavy_subpackages_still_import_them():
    code = ("from rotorfdi_bench.sim.crack import crack_stiffness_loss; "
            "crack_stiffness_loss(0.2); "
            "from rotorfdi_bench.detectors.isolation.subspace import LowPass; "
            "LowPass(50.0, 10000.0)")
    assert {"scipy.signal", "scipy.integrate"} <= set(_imported_after(code))
