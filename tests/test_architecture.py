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


# ----------------------------------------------------------------------------------------
# size rules (issue 9): modules < ~500 lines, functions < ~80 lines
# ----------------------------------------------------------------------------------------
#: Most lines of a module (the whole file).
MAX_MODULE_LINES = 500
#: Most lines of a function or method, from its ``def`` line to its last line, without its
#: docstring (a long docstring is documentation, not size).
MAX_FUNCTION_LINES = 80

#: Functions allowed to be longer: ``"path/in/package.py::Qualified.name"`` -> a phrase
#: their docstring must contain (the docstring says why the function is long).
LONG_FUNCTIONS: dict[str, str] = {}

#: Functions known to be over the limit whose split belongs to another open change; each
#: entry must still be over the limit (remove it when the split lands).
PENDING_SPLITS: dict[str, str] = {}


def _docstring_lines(node: ast.AST) -> int:
    body = getattr(node, "body", [])
    if (body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)):
        return body[0].end_lineno - body[0].lineno + 1
    return 0


def function_sizes(package_dir: Path) -> dict[str, tuple[int, str]]:
    """``"rel/path.py::Qual.name"`` -> (lines without the docstring, docstring) of every
    function and method (nested ones too) below ``package_dir``."""
    sizes: dict[str, tuple[int, str]] = {}

    def visit(node: ast.AST, rel: str, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                qual = prefix + child.name
                n = child.end_lineno - child.lineno + 1 - _docstring_lines(child)
                sizes[f"{rel}::{qual}"] = (n, ast.get_docstring(child) or "")
                visit(child, rel, qual + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, rel, prefix + child.name + ".")

    for path in sorted(package_dir.rglob("*.py")):
        rel = path.relative_to(package_dir).as_posix()
        visit(ast.parse(path.read_text(), filename=str(path)), rel, "")
    return sizes


def module_sizes(package_dir: Path) -> dict[str, int]:
    """``"rel/path.py"`` -> number of lines of every module below ``package_dir``."""
    return {path.relative_to(package_dir).as_posix(): len(path.read_text().splitlines())
            for path in sorted(package_dir.rglob("*.py"))}


def size_violations(package_dir: Path, long_functions: dict[str, str] = LONG_FUNCTIONS,
                    pending: dict[str, str] = PENDING_SPLITS) -> list[str]:
    """Modules and functions over the limits that no allow-list entry justifies."""
    problems = [f"{rel}: {n} lines > {MAX_MODULE_LINES}"
                for rel, n in module_sizes(package_dir).items() if n > MAX_MODULE_LINES]
    sizes = function_sizes(package_dir)
    for key, (n, doc) in sizes.items():
        if n <= MAX_FUNCTION_LINES or key in pending:
            continue
        if key not in long_functions:
            problems.append(f"{key}: {n} lines > {MAX_FUNCTION_LINES} (docstring excluded)")
        elif long_functions[key] not in doc:
            problems.append(f"{key}: {n} lines, its docstring does not say why "
                            f"(expected {long_functions[key]!r})")
    for key in [*long_functions, *pending]:
        if key not in sizes or sizes[key][0] <= MAX_FUNCTION_LINES:
            problems.append(f"{key}: allow-list entry no longer needed (remove it)")
    return problems


def test_modules_and_functions_stay_small():
    assert size_violations(PACKAGE_DIR) == []


def test_size_checker_reports_long_code(tmp_path):
    pkg = tmp_path / "fakepkg"
    short_body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES - 2))
    long_body = "".join(f"        x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))  # + def = 81
    doc = '        """Long on purpose: the table below is written out."""\n'
    long_doc = '    """Thirty lines of documentation.\n' + "    text\n" * 28 + '    """\n'
    _write(pkg, "ok.py", "def short():\n" + long_doc + short_body + "    return x0\n")
    assert size_violations(pkg, {}, {}) == []  # a long docstring does not count
    _write(pkg, "a.py", "class K:\n    def long(self):\n" + long_body)
    _write(pkg, "big.py", "x = 1\n" * (MAX_MODULE_LINES + 1))
    problems = size_violations(pkg, {}, {})
    assert [p.split(":")[0] for p in problems] == ["big.py", "a.py"]
    assert "a.py::K.long: 81 lines" in problems[1]
    # an allow-list entry needs the reason in the docstring, and goes stale when short
    assert "does not say why" in size_violations(pkg, {"a.py::K.long": "written out"}, {})[1]
    _write(pkg, "a.py", "class K:\n    def long(self):\n" + doc + long_body)
    assert size_violations(pkg, {"a.py::K.long": "written out"}, {}) == ["big.py: 501 lines > 500"]
    assert "no longer needed" in size_violations(pkg, {"ok.py::short": "x"}, {})[-1]
