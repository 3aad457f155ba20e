"""Self-contained HTML leaderboard: one static page, no server and no network needed.

:func:`leaderboard_page` turns result directories (run directories, or the published
folders of ``benchmarks/leaderboard/``) into one HTML document: per suite its name,
version and description, a sortable leaderboard table (readable headers and units from
:mod:`rotorfdi_bench.harness.tables`), the breakdowns per speed band, fault type and rig,
and the report plots found in ``DIR/report/`` embedded as base64 ``data:`` URIs. CSS and
the sorting script are inline; links jump between the suites. The CSV files stay the
source of truth: every number on the page is read from them (each sortable cell keeps
its CSV value in ``data-v``).

:func:`write_html_report` writes the page of one run directory (``rotorfdi-bench report
RUN_DIR --html``); ``rotorfdi-bench leaderboard DIR ... --format html`` prints the page of
several (``benchmarks/leaderboard/index.html``).
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from ..utils.jsonio import atomic_write_bytes
from .rundir import TABLE_FILES
from .tables import (
    BREAKDOWN_NOTES,
    COLUMNS,
    SUMMARY_COLUMNS,
    breakdown_columns,
    cell_text,
    header_of,
    is_missing,
    legend,
)

__all__ = ["PAGE_COLUMNS", "PLOTS", "SuitePage", "read_suite_page", "leaderboard_page",
           "write_html_report"]

#: Leaderboard columns of the page (the terminal summary without the suite column, with
#: the residual evaluation).
PAGE_COLUMNS = tuple(c for c in SUMMARY_COLUMNS if c != "suite") + ("evaluation",)

#: Report plots embedded when present in ``DIR/report/``: (file, caption).
PLOTS = (
    ("delay_vs_false_alarm.png", "Median detection delay and detection rate over the "
                                 "false-alarm rate of a threshold sweep (o: calibrated "
                                 "threshold)"),
    ("roc.png", "Episode ROC curves with AUC"),
    ("detection_rate_by_speed_band.png", "Detection rate per speed band"),
    ("example_residuals.png", "Example residuals and detector scores"),
    ("confusion_matrices.png", "Isolation: confusion matrices of the isolating detectors"),
)

_BREAKDOWN_TITLES = {"speed_band": "per speed band", "fault_type": "per fault type",
                     "rig": "per rig"}

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0;color:#1b1b1b;
background:#fafafa;line-height:1.4}
header{background:#23395d;color:#fff;padding:14px 24px}header h1{margin:0;font-size:1.4em}
header p{margin:4px 0 0;opacity:.85}nav.suites{margin-top:8px}
nav.suites a{color:#fff;margin-right:14px;font-weight:600}
main{padding:8px 24px 40px}section.suite{background:#fff;border:1px solid #ddd;
border-radius:6px;padding:12px 18px;margin:18px 0}
h2{margin:4px 0}h3{margin:18px 0 6px;font-size:1.05em}.desc{margin:4px 0 8px;max-width:70em}
.facts{color:#555;font-size:.9em}.jump{font-size:.85em;float:right}
table{border-collapse:collapse;font-size:.85em;margin:4px 0}
th,td{border:1px solid #ccc;padding:3px 7px}td{white-space:nowrap}td.num{text-align:right;
font-variant-numeric:tabular-nums}th{background:#eef1f6;vertical-align:bottom}
th.sortable{cursor:pointer;user-select:none}th.sortable:hover{background:#dde4f0}
th[aria-sort=ascending]::after{content:" \\25B2"}th[aria-sort=descending]::after{content:" \\25BC"}
tbody tr:nth-child(even){background:#f7f7f7}.legend,.note{color:#555;font-size:.8em;
max-width:80em}figure{margin:8px 12px 8px 0;max-width:48%}
figure img{max-width:100%;border:1px solid #ddd}figcaption{font-size:.8em;color:#555;
max-width:40em}.plots{display:flex;flex-wrap:wrap}details{margin:6px 0}
"""

_SORT_JS = """
(function(){
  function key(td){var v=td.getAttribute('data-v');
    if(v===null||v===''){return null;} var x=Number(v); return isNaN(x)?v:x;}
  function sortBy(th){
    var table=th.closest('table'), idx=Array.prototype.indexOf.call(th.parentNode.children,th);
    var asc=th.getAttribute('aria-sort')!=='ascending';
    table.querySelectorAll('th').forEach(function(h){h.removeAttribute('aria-sort');});
    th.setAttribute('aria-sort',asc?'ascending':'descending');
    var body=table.tBodies[0], rows=Array.prototype.slice.call(body.rows);
    rows.sort(function(a,b){var x=key(a.cells[idx]),y=key(b.cells[idx]);
      if(x===null&&y===null){return 0;} if(x===null){return 1;} if(y===null){return -1;}
      if(typeof x==='number'&&typeof y==='number'){return asc?x-y:y-x;}
      return asc?String(x).localeCompare(String(y)):String(y).localeCompare(String(x));});
    rows.forEach(function(r){body.appendChild(r);});
  }
  document.querySelectorAll('th.sortable').forEach(function(th){
    th.addEventListener('click',function(){sortBy(th);});
    th.addEventListener('keydown',function(e){if(e.key==='Enter'){sortBy(th);}});});
})();
"""


class SuitePage:
    """What the page shows of one result directory."""

    def __init__(self, name: str, version: str, description: str, facts: dict,
                 board: pd.DataFrame, breakdowns: dict[str, pd.DataFrame],
                 plots: list[tuple[str, str, bytes]]):
        self.name, self.version, self.description = name, version, description
        self.facts, self.board, self.breakdowns, self.plots = facts, board, breakdowns, plots

    @property
    def anchor(self) -> str:
        return "suite-" + "".join(ch if ch.isalnum() or ch in "-_" else "-" for ch in self.name)


def _read_csv(path: Path) -> pd.DataFrame | None:
    if not path.is_file() or path.stat().st_size == 0:
        return None
    try:
        return pd.read_csv(path)
    except pd.errors.EmptyDataError:
        return None


def read_suite_page(result_dir, report_dir=None) -> SuitePage:
    """The tables (``leaderboard*.csv``), suite facts (``run.json``) and report PNGs of
    ``result_dir`` (plots from ``report_dir``, default ``result_dir/report``)."""
    d = Path(result_dir)
    board = _read_csv(d / TABLE_FILES["leaderboard"])
    if board is None:
        raise ValueError(f"{d}: no leaderboard.csv (run `rotorfdi-bench leaderboard "
                         f"{d} --recompute` on a run directory first)")
    manifest = {}
    if (d / "run.json").is_file():
        manifest = json.loads((d / "run.json").read_text())
    suite = (manifest.get("suite_data") or {}).get("suite", {})
    scoring = (manifest.get("suite_data") or {}).get("scoring", {})
    name = str(suite.get("name") or (board["suite"].iloc[0] if len(board) else d.name))
    version = str(suite.get("version") or (board["suite_version"].iloc[0]
                                           if "suite_version" in board and len(board) else ""))
    facts = {"test episodes": suite.get("n_test_episodes"), "rigs": suite.get("n_rigs"),
             "calibration episodes per rig": suite.get("n_calibration_episodes"),
             "false-alarm target": scoring.get("fa_rate_target"),
             "package version": manifest.get("package_version")}
    breakdowns = {}
    for by in _BREAKDOWN_TITLES:
        df = _read_csv(d / TABLE_FILES[f"by_{by}"])
        if df is not None and len(df):
            breakdowns[by] = df
    rep = Path(report_dir) if report_dir is not None else d / "report"
    plots = [(f, cap, (rep / f).read_bytes()) for f, cap in PLOTS if (rep / f).is_file()]
    return SuitePage(name, version, str(suite.get("description", "")),
                     {k: v for k, v in facts.items() if v is not None}, board, breakdowns,
                     plots)


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _data_value(row, col: str) -> str:
    """The CSV value of a cell for sorting (a spread sorts by its minimum)."""
    src = {"rig_spread_detection_rate": "detection_rate_rig_min",
           "rig_spread_auc": "auc_rig_min"}.get(col, col)
    v = row.get(src)
    if is_missing(v):
        return ""
    if isinstance(v, float) and not math.isfinite(v):
        return ""
    return str(v)


def _table(df: pd.DataFrame, columns: Sequence[str], table_id: str) -> str:
    cols = [c for c in columns if c in df.columns or (
        c.startswith("rig_spread_") and {"detection_rate_rig_min", "auc_rig_min"} & set(df))]
    cols = [c for c in cols if not all(_data_value(r, c) == "" for _, r in df.iterrows())]
    numeric = {c for c in cols if c.startswith("rig_spread_")
               or (c in COLUMNS and COLUMNS[c].kind != "text")}
    head = "".join(
        f'<th class="sortable" tabindex="0" data-col="{_e(c)}" title="{_e(c)}">'
        f"{_e(header_of(c))}</th>" for c in cols)
    body = []
    for _, r in df.iterrows():
        tds = "".join(
            f'<td{" class=num" if c in numeric else ""} data-col="{_e(c)}" '
            f'data-v="{_e(_data_value(r, c))}">{_e(cell_text(r, c))}</td>' for c in cols)
        body.append(f"<tr>{tds}</tr>")
    return (f'<table id="{_e(table_id)}" class="sortable"><thead><tr>{head}</tr></thead>'
            f"<tbody>{''.join(body)}</tbody></table>"
            f'<p class="legend">{_e(legend(cols, width=10_000))}. Click a header to sort; '
            "hover it for the CSV column name.</p>")


def _section(page: SuitePage, pages: Sequence[SuitePage], i: int) -> str:
    links = ['<a href="#top">top</a>']
    if i > 0:
        links.insert(0, f'<a href="#{pages[i - 1].anchor}">&larr; {_e(pages[i - 1].name)}</a>')
    if i + 1 < len(pages):
        links.append(f'<a href="#{pages[i + 1].anchor}">{_e(pages[i + 1].name)} &rarr;</a>')
    facts = "; ".join(f"{_e(k)}: {_e(v)}" for k, v in page.facts.items())
    out = [f'<section class="suite" id="{page.anchor}">',
           f'<span class="jump">{" | ".join(links)}</span>',
           f"<h2>{_e(page.name)} <small>v{_e(page.version)}</small></h2>",
           f'<p class="desc">{_e(page.description)}</p>' if page.description else "",
           f'<p class="facts">{facts}</p>' if facts else "",
           "<h3>Leaderboard</h3>", _table(page.board, PAGE_COLUMNS, f"{page.anchor}-board")]
    for by, df in page.breakdowns.items():
        cols = [c for c in breakdown_columns(by) if c != "suite"]
        inner = (f'<p class="note">{_e(BREAKDOWN_NOTES[by])}</p>'
                 + _table(df, cols, f"{page.anchor}-{by}"))
        if by == "rig":
            out.append(f"<details><summary><b>Breakdown {_BREAKDOWN_TITLES[by]}</b>"
                       f"</summary>{inner}</details>")
        else:
            out.append(f"<h3>Breakdown {_BREAKDOWN_TITLES[by]}</h3>{inner}")
    if page.plots:
        out.append('<h3>Plots</h3><div class="plots">')
        for fname, caption, data in page.plots:
            uri = "data:image/png;base64," + base64.b64encode(data).decode("ascii")
            out.append(f'<figure><img src="{uri}" alt="{_e(caption)}" data-file="{_e(fname)}">'
                       f"<figcaption>{_e(caption)} ({_e(fname)})</figcaption></figure>")
        out.append("</div>")
    out.append("</section>")
    return "\n".join(o for o in out if o)


def leaderboard_page(pages: Sequence[SuitePage], title: str = "rotorfdi-bench leaderboard"
                     ) -> str:
    """The HTML document of ``pages`` (one section per suite, in the given order)."""
    from ..utils.version import __version__

    if not pages:
        raise ValueError("leaderboard page: no result directory given")
    nav = " ".join(f'<a href="#{p.anchor}">{_e(p.name)}</a>' for p in pages)
    sections = "\n".join(_section(p, pages, i) for i, p in enumerate(pages))
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
        f"<title>{_e(title)}</title><style>{_CSS}</style></head>\n"
        f'<body><header id="top"><h1>{_e(title)}</h1>'
        f"<p>Fault detection benchmark for gyroscopic rotor systems; page written by "
        f"rotorfdi-bench {_e(__version__)} from the result CSV files (the source of "
        f"truth). Rates are fractions of episodes, delays in ms.</p>"
        f'<nav class="suites">Suites: {nav}</nav></header>\n<main>\n{sections}\n</main>'
        f"<script>{_SORT_JS}</script></body></html>\n")


def write_html_report(run_dir, out_dir=None) -> Path:
    """Write ``index.html`` of one run directory into ``out_dir`` (default
    ``RUN_DIR/report``), embedding the report PNGs found there; returns its path."""
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "report"
    page = read_suite_page(run_dir, out)
    path = out / "index.html"
    atomic_write_bytes(path, leaderboard_page([page], f"rotorfdi-bench: suite {page.name}")
                       .encode("utf-8"))
    return path
