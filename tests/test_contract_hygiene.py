"""Contract hygiene of issue 9, item 5, checked on the source (AST and text walks).

* the ``kit`` of every detector function is typed against the ``DesignKit`` Protocol;
* functions in ``detectors/``, ``detectors/lti.py`` and ``paper/reproduce.py`` carry type
  hints on every parameter and the return value;
* detector docstrings quote no measured benchmark figures (detection / false-alarm /
  miss rates in %, AUC values: they go stale; the published leaderboards hold them);
* ``examples/README.md`` names no machine path.

The learned-state rule (fitted attributes end in ``_``) is tested on fitted detectors in
``tests/test_detector_contract.py``; read-only shared model arrays in
``tests/test_designkit.py``.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_DIR = ROOT / "rotorfdi_bench"

#: Where every function needs type hints (issue 9: "detectors, lti and reproduce").
HINTED = ["detectors", "paper/reproduce.py"]
#: Subpackages of ``detectors`` left out here, with the reason.
NOT_HINTED = {
    "detectors/mmp": "owned by the mmp change of issue 9 (its own helper adds the hints)",
    "detectors/isolation": "new isolation layer (issue 8), still being written",
}


def _py_files(rel: str) -> list[Path]:
    path = PACKAGE_DIR / rel
    files = sorted(path.rglob("*.py")) if path.is_dir() else [path]
    return [f for f in files
            if not any(f.relative_to(PACKAGE_DIR).as_posix().startswith(p + "/")
                       for p in NOT_HINTED)]


def _functions(path: Path):
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node


def missing_hints(paths: list[Path], base: Path = PACKAGE_DIR) -> list[str]:
    """``file:line name: [unannotated parameters, '->' for a missing return]``."""
    out = []
    for path in paths:
        for fn in _functions(path):
            args = [*fn.args.posonlyargs, *fn.args.args, *fn.args.kwonlyargs]
            miss = [a.arg for a in args if a.annotation is None and a.arg not in ("self", "cls")]
            miss += ["*" + a.arg for a in (fn.args.vararg, fn.args.kwarg)
                     if a is not None and a.annotation is None]
            if fn.returns is None and fn.name != "__init__":
                miss.append("->")
            if miss:
                out.append(f"{path.relative_to(base)}:{fn.lineno} {fn.name}: {miss}")
    return out


def untyped_kits(paths: list[Path], base: Path = PACKAGE_DIR) -> list[str]:
    """Parameters named ``kit`` not annotated as ``DesignKit``."""
    out = []
    for path in paths:
        for fn in _functions(path):
            for a in [*fn.args.posonlyargs, *fn.args.args, *fn.args.kwonlyargs]:
                if a.arg == "kit" and (a.annotation is None
                                       or "DesignKit" not in ast.unparse(a.annotation)):
                    out.append(f"{path.relative_to(base)}:{fn.lineno} {fn.name}")
    return out


def hinted_files() -> list[Path]:
    return [f for rel in HINTED for f in _py_files(rel)]


def test_detector_functions_have_type_hints():
    assert missing_hints(hinted_files()) == []


def test_every_kit_is_typed_against_the_design_kit_protocol():
    assert untyped_kits(hinted_files()) == []


def test_checkers_find_what_they_look_for(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def a(kit, x: int) -> int:\n    return x\n"
                 "def b(kit: 'DesignKit', *args: int):\n    pass\n"
                 "class K:\n    def __init__(self, y):\n        pass\n")
    assert missing_hints([f], tmp_path) == ["m.py:1 a: ['kit']", "m.py:3 b: ['->']",
                                            "m.py:6 __init__: ['y']"]
    assert untyped_kits([f], tmp_path) == ["m.py:1 a"]


#: A measured benchmark figure: a rate in percent or an AUC value.
MEASURED = re.compile(
    r"(detection|false[- ]alarm|miss(ed)?)[- ]rates?\b[^.\n]{0,40}?\d+(\.\d+)?\s*%"
    r"|\bAUC\b\s*(=|of|:)?\s*0?\.\d+",
    re.IGNORECASE,
)


def measured_figures(paths: list[Path]) -> list[str]:
    out = []
    for path in paths:
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef,
                                 ast.AsyncFunctionDef)):
                doc = ast.get_docstring(node) or ""
                out += [f"{path.name}: {m.group(0)!r}" for m in MEASURED.finditer(doc)]
    return out


def test_detector_docstrings_quote_no_measured_results():
    paths = sorted((PACKAGE_DIR / "detectors").rglob("*.py")) + [ROOT / "examples" /
                                                                 "custom_detector.py"]
    assert measured_figures(paths) == []


@pytest.mark.parametrize("text, hits", [
    ("The detection rate is 93.5 % on quick.", 1),
    ("false-alarm rate of 6.5 % with 20 calibration episodes", 1),
    ("AUC = 0.97 on paper-8sensor", 1),
    ("a 1 % per-episode false-alarm target", 0),
    ("1 % modal damping, +41 % fault", 0),
])
def test_measured_figure_pattern(text, hits):
    assert len(MEASURED.findall(text)) == hits


#: An absolute path of a particular machine (home, temp, work directories, drive letters).
MACHINE_PATH = re.compile(r"(?<![\w.])(/(home|Users|work|tmp|root|mnt|opt)/|[A-Za-z]:\\)")


def test_examples_readme_names_no_machine_path():
    text = (ROOT / "examples" / "README.md").read_text()
    assert MACHINE_PATH.findall(text) == []
    assert MACHINE_PATH.search("see /home/alice/rotor") and MACHINE_PATH.search(r"C:\data")
    assert not MACHINE_PATH.search("python examples/custom_detector.py --out runs/x")
