#!/usr/bin/env bash
# Re-run every suite with every built-in detector and refresh the published tables in
# benchmarks/leaderboard/ (per suite: leaderboard.csv, the breakdowns incl. per rig,
# episodes.csv, run.json; report PNGs for quick, paper-8sensor and paper-hidden;
# LEADERBOARD.md with all suites and the per-rig tables; for rotor-faults also the
# confusion matrices and the order spectra of the fault physics (scripts/fault_spectra.py); the output of
# `rotorfdi-bench reproduce` (CSV/JSON/PNG) in benchmarks/leaderboard/reproduce/).
# Usage: bash benchmarks/leaderboard/regenerate.sh
#   WORKERS=2 RUNS=runs/publish by default; SUITES="quick paper-8sensor" for a subset;
#   DETECTORS=uio,mmp to restrict (default: every built-in detector of the package);
#   REPRODUCE=0 to skip the reproduction.
#   CHECK=1: do not publish; re-run the suites and check with `rotorfdi-bench compare` that
#   every non-timing cell of the published CSVs is reproduced exactly (exit 1 otherwise);
#   runs go to a fresh temporary directory unless RUNS is set.
#   PAGES_ONLY=1: run nothing; rebuild LEADERBOARD.md, index.html and index.png from the
#   published folders present.
# Besides LEADERBOARD.md (markdown tables) it writes index.html, one self-contained page
# (sortable tables, breakdowns, the report plots inline; `rotorfdi-bench leaderboard
# --format html`), and index.png, a screenshot of it by headless Chromium (if installed).
# Per-suite wall times go to stderr and to $RUNS/timings.txt. Runs resume: re-running after
# an interruption computes only what is missing (delete $RUNS for a clean run).
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN="${ROTORFDI_BENCH:-rotorfdi-bench}"
BIN_PATH="$(command -v "$BIN")" || { echo "regenerate.sh: $BIN not found (set ROTORFDI_BENCH)" >&2; exit 2; }
PY="${PYTHON:-$(dirname "$BIN_PATH")/python}"
CHECK="${CHECK:-0}"
if [ "$CHECK" != "0" ]; then
  # a check computes everything afresh (a resumed run would compare the published files
  # with themselves) unless RUNS names a directory on purpose
  RUNS="${RUNS:-$(mktemp -d "${TMPDIR:-/tmp}/rotorfdi-check.XXXXXX")}"
else
  RUNS="${RUNS:-runs/publish}"
fi
WORKERS="${WORKERS:-2}"
DETECTORS="${DETECTORS:-$("$PY" -c 'from rotorfdi_bench.detectors.registry import BUILTIN_DETECTORS as B; print(",".join(B))')}"
SUITES="${SUITES:-quick paper-8sensor paper-hidden testrig-4sensor runup sensor-faults mixed ross-example isolation-unbalance isolation-runup isolation-sensors isolation-mixed rotor-faults}"
# the isolation suites (issue 10) run the built-in isolating detectors
ISO_DETECTORS="${ISO_DETECTORS:-$("$PY" -c 'from rotorfdi_bench.detectors.registry import BUILTIN_ISOLATORS as B; print(",".join(B))')}"
REPRODUCE="${REPRODUCE:-1}"
PAGES_ONLY="${PAGES_ONLY:-0}"
COMMIT="$(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
if [ "$PAGES_ONLY" != "0" ]; then
  present=""
  for s in $SUITES; do
    if [ -f "benchmarks/leaderboard/$s/leaderboard.csv" ]; then present="$present $s"; fi
  done
  SUITES="$present"
  REPRODUCE=0
  # the published runs' commit, not the current one
  COMMIT="$(grep -o 'started at commit [0-9a-f]*' benchmarks/leaderboard/LEADERBOARD.md 2>/dev/null \
            | head -1 | awk '{print $4}')"
  COMMIT="${COMMIT:-unknown}"
fi
mkdir -p "$RUNS"
: > "$RUNS/timings.txt"
t_all=$(date +%s)
failed=""
for s in $SUITES; do
  if [ "$PAGES_ONLY" != "0" ]; then continue; fi
  start=$(date +%s)
  dets="$DETECTORS"
  case "$s" in
    isolation-*) dets="$ISO_DETECTORS" ;;
    rotor-faults) dets="$DETECTORS,$ISO_DETECTORS" ;;  # issue 11: detection and isolation
  esac
  "$BIN" run --suite "$s" --detectors "$dets" --out "$RUNS/$s" --workers "$WORKERS" --no-progress
  echo "$s: $(( $(date +%s) - start )) s wall" | tee -a "$RUNS/timings.txt" >&2
  if [ "$CHECK" != "0" ]; then
    "$BIN" compare "benchmarks/leaderboard/$s" "$RUNS/$s" || failed="$failed $s"
    continue
  fi
  mkdir -p "benchmarks/leaderboard/$s"
  cp "$RUNS/$s"/leaderboard*.csv "$RUNS/$s/episodes.csv" "$RUNS/$s/run.json" "benchmarks/leaderboard/$s/"
  case "$s" in
    quick|paper-8sensor|paper-hidden) "$BIN" report "$RUNS/$s" --out "benchmarks/leaderboard/$s/report" >/dev/null ;;
    isolation-*|rotor-faults) cp "$RUNS/$s/confusion.csv" "benchmarks/leaderboard/$s/"
                 "$BIN" report "$RUNS/$s" --out "benchmarks/leaderboard/$s/report" >/dev/null ;;
  esac
  if [ "$s" = "rotor-faults" ]; then  # order spectra of the fault physics versus speed
    "$PY" scripts/fault_spectra.py --out "benchmarks/leaderboard/$s/spectra" >/dev/null
  fi
done
if [ "$CHECK" != "0" ]; then
  if [ -n "$failed" ]; then echo "regenerate.sh: not reproduced:$failed" >&2; exit 1; fi
  echo "regenerate.sh: every published leaderboard of $SUITES reproduced exactly" >&2
  exit 0
fi
if [ "$REPRODUCE" != "0" ]; then
  start=$(date +%s)
  "$BIN" reproduce --out "$RUNS/reproduce" --quiet
  mkdir -p benchmarks/leaderboard/reproduce
  cp "$RUNS/reproduce"/*.csv "$RUNS/reproduce"/*.json "$RUNS/reproduce"/*.png benchmarks/leaderboard/reproduce/
  echo "reproduce: $(( $(date +%s) - start )) s wall" | tee -a "$RUNS/timings.txt" >&2
fi
echo "total: $(( $(date +%s) - t_all )) s wall" | tee -a "$RUNS/timings.txt" >&2
dirs=""
for s in $SUITES; do dirs="$dirs benchmarks/leaderboard/$s"; done
{
  echo "# Published leaderboards"
  echo
  echo "Regenerate: \`bash benchmarks/leaderboard/regenerate.sh\` (every suite, detectors"
  echo "$DETECTORS, \`--workers $WORKERS\`); columns in docs/SCORING.md. Runs started at commit $COMMIT."
  echo "Each suite runs on several rigs (unbalance layouts); rates and AUC pool all rigs, the"
  echo "\`*_rig_min\` / \`*_rig_max\` columns give their range over the rigs."
  echo
  echo "Browsable page with sortable tables, every breakdown and the plots: [index.html](index.html)"
  echo "(self-contained; screenshot [index.png](index.png))."
  echo
  # shellcheck disable=SC2086
  "$BIN" leaderboard $dirs --format markdown
  for s in $SUITES; do
    if [ ! -f "benchmarks/leaderboard/$s/leaderboard_by_rig.csv" ]; then continue; fi
    echo
    echo "## $s: per rig"
    echo
    "$BIN" leaderboard "benchmarks/leaderboard/$s" --by rig --format markdown
  done
  if [ -d benchmarks/leaderboard/mixed ]; then
    echo
    echo "## mixed: per fault type (each row with all fault-free episodes as negatives)"
    echo
    "$BIN" leaderboard benchmarks/leaderboard/mixed --by fault_type --format markdown
  fi
} > benchmarks/leaderboard/LEADERBOARD.md
cat benchmarks/leaderboard/LEADERBOARD.md
# shellcheck disable=SC2086
"$BIN" leaderboard $dirs --format html > benchmarks/leaderboard/index.html.tmp
mv benchmarks/leaderboard/index.html.tmp benchmarks/leaderboard/index.html
CHROMIUM="$(command -v chromium || command -v chromium-browser || true)"
if [ -n "$CHROMIUM" ]; then
  sandbox=""
  if [ "$(id -u)" = "0" ]; then sandbox="--no-sandbox"; fi  # chromium refuses root otherwise
  # shellcheck disable=SC2086
  "$CHROMIUM" --headless --disable-gpu --hide-scrollbars $sandbox --window-size=1400,2200 \
    --screenshot="$PWD/benchmarks/leaderboard/index.png" \
    "file://$PWD/benchmarks/leaderboard/index.html" 2>/dev/null
  echo "index.html and its screenshot index.png written to benchmarks/leaderboard/" >&2
else
  echo "index.html written; no chromium for the screenshot index.png (apt-get install chromium)" >&2
fi
