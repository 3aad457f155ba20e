"""Import direction of the package layers (docs/ARCHITECTURE.md, README "Project layout").

An AST walk over every module of ``rotorfdi_bench`` resolves each import (absolute and
relative, at module level or inside functions) to the top-level subpackage it reaches
and checks it against :data:`ALLOWED`::

    utils < physics < sim < episodes < envs
                            episodes < detectors < harness < paper < cli

``detectors`` never import ``envs`` and ``envs`` never import ``detectors``; ``utils``
imports nothing from the package. The package root (``rotorfdi_bench/__init__.py``:
the public API, version and Gymnasium registration) sits on top: it may import every
layer, and no layer imports it (the version is ``utils.version``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "rotorfdi_bench"

#: Top-level name of the package root itself (``rotorfdi_bench/__init__.py``).
ROOT = "<root>"

_BELOW_ENVS = {"utils", "physics", "sim", "episodes"}
#: Layer -> the layers its modules may import (its own layer is always allowed).
ALLOWED: dict[str, set[str]] = {
    "utils": set(),
    "physics": {"utils"},
    "sim": {"utils", "physics"},
    "episodes": {"utils", "physics", "sim"},
    "envs": _BELOW_ENVS,
    "detectors": _BELOW_ENVS,
    "harness": _BELOW_ENVS | {"detectors"},
    "paper": _BELOW_ENVS | {"detectors", "harness"},
    "cli": _BELOW_ENVS | {"envs", "detectors", "harness", "paper"},
    # the root re-exports the public API (lazily: tests/test_public_api.py checks that
    # ``import rotorfdi_bench`` loads no layer beyond utils)
    ROOT: _BELOW_ENVS | {"envs", "detectors", "harness", "paper", "cli"},
}


def _module_parts(path: Path, package_dir: Path, package: str) -> tuple[list[str], list[str]]:
    """Dotted parts of the module at ``path`` and of the package it lives in."""
    parts = [package, *path.relative_to(package_dir).with_suffix("").parts]
    if parts[-1] == "__init__":
        parts = parts[:-1]
        return parts, parts
    return parts, parts[:-1]


def _is_module(package_dir: Path, package: str, dotted: list[str]) -> bool:
    sub = package_dir.joinpath(*dotted[1:]) if len(dotted) > 1 else package_dir
    return sub.with_suffix(".py").is_file() or (sub / "__init__.py").is_file()


def _imported_modules(node: ast.AST, pkg: list[str], package_dir: Path,
                      package: str) -> list[list[str]]:
    """Dotted module paths one import statement reaches (only those inside ``package``)."""
    if isinstance(node, ast.Import):
        targets = [alias.name.split(".") for alias in node.names]
    elif isinstance(node, ast.ImportFrom):
        if node.level:
            base = pkg[:len(pkg) - (node.level - 1)]
        else:
            base = []
        mod = base + (node.module.split(".") if node.module else [])
        # ``from X import name``: name is a module if such a file exists, else an attribute
        targets = []
        for alias in node.names:
            candidate = [*mod, alias.name]
            targets.append(candidate if _is_module(package_dir, package, candidate) else mod)
    else:
        return []
    return [t for t in targets if t and t[0] == package]


def layer_violations(package_dir: Path, package: str = "rotorfdi_bench",
                     allowed: dict[str, set[str]] = ALLOWED) -> list[str]:
    """Every import of a module of ``package_dir`` that goes against ``allowed``.

    Returns lines ``"<file>:<line>: <layer> imports <target layer> (<module>)"``; a
    module in an unknown top-level subpackage is reported too.
    """
    problems = []
    for path in sorted(package_dir.rglob("*.py")):
        mod, pkg = _module_parts(path, package_dir, package)
        layer = mod[1] if len(mod) > 1 else ROOT
        rel = path.relative_to(package_dir.parent)
        if layer not in allowed:
            problems.append(f"{rel}:1: unknown layer {layer!r} (add it to the layer rules)")
            continue
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            for target in _imported_modules(node, pkg, package_dir, package):
                dst = target[1] if len(target) > 1 else ROOT
                if dst != layer and dst not in allowed[layer]:
                    problems.append(f"{rel}:{node.lineno}: {layer} imports {dst} "
                                    f"({'.'.join(target)})")
    return problems


def test_package_imports_run_one_way_down_the_layers():
    assert layer_violations(PACKAGE_DIR) == []


def test_every_subpackage_has_a_layer():
    subpackages = {p.parent.name for p in PACKAGE_DIR.glob("*/__init__.py")}
    assert subpackages == set(ALLOWED) - {ROOT}


def _write(root: Path, rel: str, text: str = "") -> None:
    path = root / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


@pytest.fixture
def fake_package(tmp_path):
    """A package with every layer and legal imports only."""
    pkg = tmp_path / "fakepkg"
    _write(pkg, "__init__.py", "from .utils.version import __version__\n")
    for layer in set(ALLOWED) - {ROOT}:
        _write(pkg, f"{layer}/__init__.py")
    _write(pkg, "physics/fe.py", "from ..utils import helpers\nimport fakepkg.utils\n")
    _write(pkg, "utils/helpers.py", "import json\n")
    _write(pkg, "harness/runner.py",
           "from ..utils.version import __version__\nfrom ..detectors import base\n"
           "def f():\n    from fakepkg.episodes import x\n")
    _write(pkg, "detectors/base.py", "from . import other\nfrom ..episodes import recording\n")
    return pkg


def test_checker_accepts_legal_imports(fake_package):
    assert layer_violations(fake_package, "fakepkg") == []


@pytest.mark.parametrize("rel, text, expected", [
    ("utils/bad.py", "from ..physics import fe\n", "utils imports physics"),
    ("utils/bad.py", "from .. import __version__\n", "utils imports <root>"),
    ("harness/bad.py", "from .. import __version__\n", "harness imports <root>"),
    ("cli/bad.py", "import fakepkg\n", "cli imports <root>"),
    ("detectors/bad.py", "from fakepkg.envs.core import Env\n", "detectors imports envs"),
    ("envs/bad.py", "import fakepkg.detectors.base\n", "envs imports detectors"),
    ("physics/bad.py", "def lazy():\n    from ..harness import runner\n",
     "physics imports harness"),
    ("episodes/sub/bad.py", "from ...detectors import base\n", "episodes imports detectors"),
    ("harness/bad.py", "from ..cli import main\n", "harness imports cli"),
    ("sim/bad.py", "from .. import envs\n", "sim imports envs"),
    ("newlayer/__init__.py", "", "unknown layer 'newlayer'"),
])
def test_checker_reports_a_violating_import(fake_package, rel, text, expected):
    _write(fake_package, rel, text)
    problems = layer_violations(fake_package, "fakepkg")
    assert len(problems) == 1 and expected in problems[0], problems
    assert problems[0].startswith(str(Path("fakepkg") / rel))


LAYER_LINES = ("utils < physics < sim < episodes < envs",
               "episodes < detectors < harness < paper < cli")


@pytest.mark.parametrize("doc", ["README.md", "docs/ARCHITECTURE.md"])
def test_docs_show_the_same_layers(doc):
    """README's layout section and docs/ARCHITECTURE.md show the picture tested here."""
    text = (PACKAGE_DIR.parent / doc).read_text()
    lines = [ln.strip() for ln in text.splitlines()]
    for layer_line in LAYER_LINES:
        assert layer_line in lines, (doc, layer_line)
    for layer in set(ALLOWED) - {ROOT}:
        assert any(ln.startswith(f"{layer}/") for ln in lines), (doc, layer)
