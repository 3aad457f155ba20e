"""The Sphinx documentation: it builds with warnings as errors and covers every module."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from optional_extras import importorskip_extra

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PACKAGE = ROOT / "rotorfdi_bench"


def _conf():
    spec = importlib.util.spec_from_file_location("docs_conf", DOCS / "conf.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_layer_has_an_api_page_listing_all_its_modules():
    conf = _conf()
    layers = {p.parent.name for p in PACKAGE.glob("*/__init__.py")}
    pages = {}
    for page in (DOCS / "api").glob("*.rst"):
        found = re.search(r"^\.\. api-modules: rotorfdi_bench\.(\w+)$", page.read_text(), re.M)
        if found:
            pages[found.group(1)] = page
    assert set(pages) == layers
    index = (DOCS / "api" / "index.rst").read_text()
    assert all(f"   {layer}\n" in index for layer in layers)  # in the toctree
    modules = conf.package_modules("rotorfdi_bench.sim")
    assert modules[0] == "rotorfdi_bench.sim" and "rotorfdi_bench.sim.faults" in modules
    assert len(modules) == len(list((PACKAGE / "sim").rglob("*.py")))


def test_guide_pages_are_the_readme_sections():
    sections = _conf().readme_sections((ROOT / "README.md").read_text())
    assert not _conf()._MARKER.search((DOCS / "CONTRIBUTING.md").read_text())  # quoted only
    marker = _conf()._MARKER
    pages = {}
    for page in [DOCS / "index.md", *(DOCS / "guide").glob("*.md")]:
        found = marker.search(page.read_text())
        assert found, page
        pages[found.group(1)] = page
    missing = sorted(set(sections) - set(pages))
    assert not missing, (f"README sections without a docs page: {missing}; add "
                         "docs/guide/NAME.md holding '<!-- readme-section: TITLE -->' and "
                         "list it in the toctree of docs/index.md")
    assert set(pages) <= set(sections), sorted(set(pages) - set(sections))  # stale pages
    toctree = (DOCS / "index.md").read_text()
    unlisted = [p.stem for p in pages.values() if p.parent.name == "guide"
                and f"guide/{p.stem}\n" not in toctree]
    assert not unlisted, unlisted


@pytest.mark.slow
def test_sphinx_build_has_no_warnings(tmp_path):
    for module in ("sphinx", "numpydoc", "myst_parser"):
        importorskip_extra(module, "docs")  # CI (ROTORFDI_REQUIRE_EXTRAS=1): a failure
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
