"""Shared pieces of the hostile-input tests (issue 12): payloads, suites, runs, processes."""

from __future__ import annotations

import json
import os
from pathlib import Path

from test_runner import FakeSource, fake_factory, make_suite

from rotorfdi_bench.harness.runner import DetectorSpec, run_suite
from rotorfdi_bench.harness.suites import load_suite

__all__ = ["PWNED", "SLEEPY", "ShellOnUnpickle", "suite_toml", "fake_run", "children_of",
           "is_alive"]

PWNED = "PWNED_BY_DATA"


class ShellOnUnpickle:
    """A pickle payload that runs a shell command when loaded."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (os.system, (f"touch {self.path}",))


def suite_toml(detectors: str, extra: str = "", name: str = "evil") -> str:
    base = load_suite("quick").to_dict()
    lines = [f'[suite]\nname = "{name}"\nversion = "1"\nn_test_episodes = 1\n'
             f"n_calibration_episodes = 0\ndetectors = {detectors}\n",
             "[seeds]\ntest_start = 100\ncalibration = 7\n", extra, "[scenario]"]
    for k, v in base["scenario"].items():
        lines.append(f"{k} = {json.dumps(v)}")
    return "\n".join(lines) + "\n"


def fake_run(tmp_path, out="run", n=4):
    suite = make_suite(n)
    specs = [DetectorSpec("mean", "mean", {})]
    msgs = []
    res = run_suite(suite, specs, tmp_path / out, workers=1, progress=False,
                    detector_factory=fake_factory, source=FakeSource(), log=msgs.append)
    return res, msgs


SLEEPY = '''
import os, time


class Sleepy:
    def __init__(self, n_calibration=0, calibration_seed=0):
        self.n_calibration, self.calibration_seed = n_calibration, calibration_seed

    def get_params(self):
        return {"n_calibration": self.n_calibration, "calibration_seed": self.calibration_seed}

    def fit(self, kit):
        self.threshold_ = 1.0
        return self

    def score(self, rec):
        open(os.path.join(os.environ["SLEEPY_MARKS"], str(os.getpid())), "w").close()
        time.sleep(120)
'''


def children_of(pid: int) -> list[int]:
    out = []
    for stat_file in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat_file.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat_file.parent.name))
    return out


def is_alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")
