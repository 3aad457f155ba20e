"""The Sphinx documentation: it builds with warnings as errors and covers every module."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PACKAGE = ROOT / "rotorfdi_bench"


def _conf():
    spec = importlib.util.spec_from_file_location("docs_conf", DOCS / "conf.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _modules() -> set[str]:
    out = set()
    for p in PACKAGE.rglob("*.py"):
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__main__":
            continue
        out.add(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return out


def test_every_module_has_an_api_page_entry():
    documented = set()
    for page in (DOCS / "api").glob("*.rst"):
        documented |= set(re.findall(r"^\.\. automodule:: (\S+)$", page.read_text(), re.M))
    assert _modules() <= documented, sorted(_modules() - documented)
    assert documented <= _modules(), sorted(documented - _modules())  # no stale entries


def test_guide_pages_are_the_readme_sections():
    sections = _conf().readme_sections((ROOT / "README.md").read_text())
    marker = re.compile(r"<!-- readme-section: (.+?) -->")
    pages = {}
    for page in [DOCS / "index.md", *(DOCS / "guide").glob("*.md")]:
        found = marker.search(page.read_text())
        assert found, page
        pages[found.group(1)] = page
    assert set(pages) == set(sections), (sorted(pages), sorted(sections))


@pytest.mark.slow
def test_sphinx_build_has_no_warnings(tmp_path):
    for module in ("sphinx", "numpydoc", "myst_parser"):
        if importlib.util.find_spec(module) is None:
            pytest.skip(f"{module} not installed (optional extra: pip install -e '.[docs]')")
    out = tmp_path / "html"
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q",
                           "-b", "html", str(DOCS), str(out)],
                          capture_output=True, text=True, timeout=1200, cwd=ROOT)
    elapsed = time.perf_counter() - t0
    assert proc.returncode == 0, f"sphinx-build failed after {elapsed:.0f} s:\n{proc.stderr}"
    assert proc.stderr.strip() == "", proc.stderr
    quick = (out / "guide" / "quickstart.html").read_text()
    assert "Run the tests (all of them" in quick  # the README text, not the stub
    episodes = (out / "api" / "episodes.html").read_text()
    assert "to_pandas" in episodes and "make_episode" in episodes
    assert "decision_function" in (out / "api" / "detectors.html").read_text()
    assert (out / "SCORING.html").is_file() and (out / "ARCHITECTURE.html").is_file()
