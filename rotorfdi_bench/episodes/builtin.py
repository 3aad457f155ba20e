"""Built-in scenarios: the ``[scenario]`` tables of the built-in benchmark suites.

The suite files ``rotorfdi_bench/harness/suites/*.toml`` ship with the package as
package data and are the only definition of the built-in scenarios: the scenario
named NAME (``get_scenario("quick")``, ``DesignKit("quick")``,
``gymnasium.make(..., scenario="quick")``, ``base = "quick"`` in a scenario table)
is the ``[scenario]`` table of the built-in suite NAME, so all of them see exactly
the episodes of that suite.

The files are read with :mod:`importlib.resources` relative to the top-level
package (so they are found in an installed wheel as well as in a checkout) and
without importing :mod:`rotorfdi_bench.harness`, which sits above this layer;
the harness parses the other tables of the same files
(:mod:`rotorfdi_bench.harness.suites`). User suites (``$ROTORFDI_BENCH_SUITES``)
are a harness matter and never change a built-in scenario.
"""

from __future__ import annotations

import copy
import functools
from importlib import resources
from typing import TYPE_CHECKING, Any

from ..utils.tomlio import read_toml

if TYPE_CHECKING:  # importlib.resources.abc from Python 3.11 on, importlib.abc before
    from importlib.resources.abc import Traversable

__all__ = [
    "SUITES_RESOURCE",
    "builtin_suites_root",
    "builtin_suite_names",
    "builtin_suite_file",
    "read_builtin_suite",
    "builtin_scenario_table",
]

#: Location of the built-in suite files inside the ``rotorfdi_bench`` package.
SUITES_RESOURCE = ("harness", "suites")
_SUFFIX = ".toml"


def builtin_suites_root() -> Traversable:
    """The package-data directory of the built-in suite files."""
    root = resources.files("rotorfdi_bench")
    for part in SUITES_RESOURCE:
        root = root.joinpath(part)  # one part per call: Python 3.10 takes a single name
    return root


@functools.lru_cache(maxsize=1)
def _files() -> dict[str, Traversable]:
    return {
        entry.name[: -len(_SUFFIX)]: entry
        for entry in builtin_suites_root().iterdir()
        if entry.name.endswith(_SUFFIX) and entry.is_file()
    }


def builtin_suite_names() -> list[str]:
    """Names of the built-in suites (and so of the built-in scenarios), sorted."""
    return sorted(_files())


def builtin_suite_file(name: str) -> Traversable:
    """The file of the built-in suite ``name``; ValueError listing the names if there is none."""
    files = _files()
    if not isinstance(name, str) or name not in files:
        raise ValueError(f"scenario must be one of {sorted(files)}, got {name!r}")
    return files[name]


@functools.lru_cache(maxsize=None)
def _parsed(name: str) -> dict[str, Any]:
    return read_toml(builtin_suite_file(name))


def read_builtin_suite(name: str) -> dict[str, Any]:
    """All tables of the built-in suite file ``name`` (a fresh copy, safe to modify)."""
    return copy.deepcopy(_parsed(name))


def builtin_scenario_table(name: str) -> dict[str, Any]:
    """The ``[scenario]`` table of the built-in suite ``name`` (a fresh copy)."""
    data = read_builtin_suite(name)
    table = data.get("scenario")
    if not isinstance(table, dict):
        raise ValueError(f"built-in suite file {builtin_suite_file(name)} has no [scenario] table")
    return table
