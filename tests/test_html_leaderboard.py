"""HTML leaderboard: a self-contained page, checked in headless Chromium.

The static checks read the HTML text; the browser test loads the page in Debian's
``chromium`` (``--headless --dump-dom``) with a script that clicks column headers, and
reads from the rendered DOM that the tables and images are there and that a click
sorts the rows. Without chromium the browser test is skipped, unless
``ROTORFDI_REQUIRE_CHROMIUM=1`` (set by ``.ci/run``, which installs it) makes it fail.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import subprocess
from html.parser import HTMLParser

import pandas as pd
import pytest
from test_runner import _run

from rotorfdi_bench.cli.main import main
from rotorfdi_bench.harness.html import write_html_report
from rotorfdi_bench.harness.report import REPORT_FILES, make_report


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    out = tmp_path_factory.mktemp("html") / "run"
    _run(out, workers=1)
    make_report(out)
    path = write_html_report(out)
    return out, path


class _Dom(HTMLParser):
    """Tables (id -> header data-col list and rows of (data-col, data-v, text)) and imgs."""

    def __init__(self):
        super().__init__()
        self.tables, self.imgs, self.body_attrs, self.sorted_th = {}, [], {}, []
        self._table = self._row = self._cell = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "body":
            self.body_attrs = a
        elif tag == "table":
            self._table = self.tables.setdefault(a.get("id"), {"cols": [], "rows": []})
        elif tag == "th" and self._table is not None:
            self._table["cols"].append(a.get("data-col"))
            if a.get("aria-sort"):
                self.sorted_th.append((a.get("data-col"), a["aria-sort"]))
        elif tag == "tr" and self._table is not None:
            self._row = []
        elif tag == "td" and self._row is not None:
            self._cell = [a.get("data-col"), a.get("data-v"), ""]
        elif tag == "img":
            self.imgs.append(a)

    def handle_data(self, data):
        if self._cell is not None:
            self._cell[2] += data

    def handle_endtag(self, tag):
        if tag == "td" and self._cell is not None:
            self._row.append(tuple(self._cell))
            self._cell = None
        elif tag == "tr" and self._row:
            self._table["rows"].append(self._row)
            self._row = None
        elif tag == "table":
            self._table = None


def _parse(text: str) -> _Dom:
    dom = _Dom()
    dom.feed(text)
    return dom


def _column(table: dict, col: str) -> list[str]:
    return [dict((c, v) for c, v, _ in row)[col] for row in table["rows"]]


def test_page_is_self_contained_and_reads_the_csv(page):
    run_dir, path = page
    text = path.read_text(encoding="utf-8")
    # no network: every src/href is a data: URI or an in-page anchor, no external CSS/JS
    for url in re.findall(r'(?:src|href)="([^"]*)"', text):
        assert url.startswith(("data:image/png;base64,", "#")), url
    assert "@import" not in text and "url(" not in text
    dom = _parse(text)
    board_id = "suite-fake-board"
    assert set(dom.tables) >= {board_id, "suite-fake-speed_band", "suite-fake-fault_type",
                               "suite-fake-rig"}
    csv = pd.read_csv(run_dir / "leaderboard.csv", dtype=str, keep_default_na=False)
    board = dom.tables[board_id]
    assert _column(board, "detector") == list(csv["detector"])
    assert _column(board, "detection_rate") == list(csv["detection_rate"])  # exact CSV text
    # readable headers with units
    assert "delay median [ms]" in text and "false alarms per hour" in text
    # every report PNG embedded, decodable as PNG
    assert sorted(i["data-file"] for i in dom.imgs) == sorted(REPORT_FILES)
    for img in dom.imgs:
        data = base64.b64decode(img["src"].split(",", 1)[1])
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert "fake" in text and "v1" in text  # suite name and version


def test_leaderboard_html_format_links_suites(page, tmp_path, capsys):
    run_dir, _ = page
    other = tmp_path / "other"
    shutil.copytree(run_dir, other)
    data = json.loads((other / "run.json").read_text())
    data["suite_data"]["suite"]["name"] = "second"
    (other / "run.json").write_text(json.dumps(data))
    assert main(["leaderboard", str(run_dir), str(other), "--format", "html"]) == 0
    text = capsys.readouterr().out
    assert 'id="suite-fake"' in text and 'id="suite-second"' in text
    assert 'href="#suite-second"' in text and 'href="#suite-fake"' in text
    assert main(["leaderboard", str(run_dir), "--format", "html", "--by", "rig"]) == 2


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


_PROBE = """<script>
window.addEventListener('load', function () {
  var out = {};
  function col(table, name) {
    return Array.prototype.map.call(table.tBodies[0].rows, function (r) {
      return r.querySelector('td[data-col="' + name + '"]').getAttribute('data-v'); });
  }
  var t = document.getElementById('suite-fake-board');
  out.before = col(t, 'detector');
  var th = t.querySelector('th[data-col="detector"]');
  th.click(); out.asc = col(t, 'detector');
  th.click(); out.desc = col(t, 'detector');
  var nth = t.querySelector('th[data-col="score_time_per_sample_s"]');
  nth.click(); out.num_asc = col(t, 'score_time_per_sample_s');
  nth.click(); out.num_desc = col(t, 'score_time_per_sample_s');
  th.click(); th.click();  /* leave it sorted by detector, descending */
  out.img = Array.prototype.map.call(document.images, function (i) {
    return [i.naturalWidth, i.naturalHeight, i.getBoundingClientRect().width]; });
  document.body.setAttribute('data-probe', JSON.stringify(out));
});
</script></body>"""


def _chromium_args(exe: str) -> list[str]:
    args = [exe, "--headless", "--disable-gpu", "--no-first-run", "--hide-scrollbars"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        args.append("--no-sandbox")  # chromium refuses to run as root with its sandbox
    return args


@pytest.mark.slow
def test_rendered_in_headless_chromium_tables_images_and_sorting(page, tmp_path):
    exe = _chromium()
    if exe is None:
        if os.environ.get("ROTORFDI_REQUIRE_CHROMIUM") == "1":
            pytest.fail("chromium not found but ROTORFDI_REQUIRE_CHROMIUM=1")
        pytest.skip("chromium not installed (apt-get install chromium)")
    _, path = page
    probe = tmp_path / "probe.html"
    probe.write_text(path.read_text(encoding="utf-8").replace("</body>", _PROBE, 1),
                     encoding="utf-8")
    res = subprocess.run(_chromium_args(exe) + ["--virtual-time-budget=10000", "--dump-dom",
                                               probe.as_uri()],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    dom = _parse(res.stdout)
    out = json.loads(dom.body_attrs["data-probe"])
    assert out["asc"] == sorted(out["before"]) and out["desc"] == sorted(out["before"])[::-1]
    assert out["asc"] != out["desc"]  # the click really reordered the rows
    nums = [float(v) for v in out["num_asc"]]
    assert nums == sorted(nums) and [float(v) for v in out["num_desc"]] == sorted(nums)[::-1]
    # the rendered DOM: tables with rows, the last sort's state, images decoded and laid out
    board = dom.tables["suite-fake-board"]
    assert len(board["rows"]) == 2 and _column(board, "detector") == out["desc"]
    assert ("detector", "descending") in dom.sorted_th
    assert len(dom.tables) == 4 and all(t["rows"] for t in dom.tables.values())
    assert len(out["img"]) == len(REPORT_FILES)
    assert all(w > 200 and h > 200 and shown > 100 for w, h, shown in out["img"])
    shot = tmp_path / "shot.png"
    res = subprocess.run(_chromium_args(exe) + ["--window-size=1200,900",
                                               f"--screenshot={shot}", path.as_uri()],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and shot.stat().st_size > 20_000, res.stderr[-2000:]
