"""Suite files of the real scenario for tests of the runner (small, fast, 8 sensors)."""

from __future__ import annotations

#: A small real suite: constant speeds drawn from 200..``speed_max`` rad/s, the paper's
#: left-disc fault or fault-free, 0.5 s episodes (``str.format`` fields ``name``, ``n``
#: test episodes, ``speed_max`` and ``n_examples``).
REAL_SUITE = """
[suite]
name = "{name}"
version = "test"
n_test_episodes = {n}
n_calibration_episodes = 3
episodes_per_task = 2

[seeds]
test_start = 5000
calibration = 1

[scoring]
warmup_s = 0.2
n_examples = {n_examples}
speed_bands_hz = [0, 50, 100, 150]

[scenario]
name = "{name}"
n_sensors = 8
duration_s = 0.5
speed_profile = "constant"
speed_min_rad_s = 200.0
speed_max_rad_s = {speed_max}
fault_types = ["disc_unbalance"]
fault_free_probability = 0.4
onset_min_s = 0.25
onset_max_s = 0.35
"""


def real_suite_text(name: str, n: int, speed_max_rad_s: float, n_examples: int = 2) -> str:
    """The TOML text of :data:`REAL_SUITE` with these fields."""
    return REAL_SUITE.format(name=name, n=n, speed_max=float(speed_max_rad_s),
                             n_examples=n_examples)
