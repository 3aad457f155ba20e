#!/usr/bin/env bash
# Re-run every suite with every built-in detector and refresh the published tables in
# benchmarks/leaderboard/ (per suite: leaderboard.csv, the breakdowns, episodes.csv;
# report PNGs for quick and paper-8sensor; LEADERBOARD.md with all suites).
# Usage: bash benchmarks/leaderboard/regenerate.sh   (WORKERS=2 RUNS=runs/publish by default)
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN="${ROTORFDI_BENCH:-rotorfdi-bench}"
RUNS="${RUNS:-runs/publish}"
WORKERS="${WORKERS:-2}"
DETECTORS="uio,mmp,observer,signal,oracle"
SUITES="${SUITES:-quick paper-8sensor testrig-4sensor runup sensor-faults mixed}"
COMMIT="$(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
for s in $SUITES; do
  start=$(date +%s)
  "$BIN" run --suite "$s" --detectors "$DETECTORS" --out "$RUNS/$s" --workers "$WORKERS" --no-progress
  echo "$s: $(( $(date +%s) - start )) s wall" >&2
  mkdir -p "benchmarks/leaderboard/$s"
  cp "$RUNS/$s"/leaderboard*.csv "$RUNS/$s/episodes.csv" "$RUNS/$s/run.json" "benchmarks/leaderboard/$s/"
  case "$s" in
    quick|paper-8sensor) "$BIN" report "$RUNS/$s" --out "benchmarks/leaderboard/$s/report" >/dev/null ;;
  esac
done
dirs=""
for s in $SUITES; do dirs="$dirs benchmarks/leaderboard/$s"; done
{
  echo "# Published leaderboards"
  echo
  echo "Regenerate: \`bash benchmarks/leaderboard/regenerate.sh\` (every suite, every built-in"
  echo "detector, \`--workers $WORKERS\`); columns in docs/SCORING.md. Runs started at commit $COMMIT."
  echo
  "$BIN" leaderboard $dirs
  if [ -d benchmarks/leaderboard/mixed ]; then
    echo
    echo "## mixed: per fault type (each row with all fault-free episodes as negatives)"
    echo
    "$BIN" leaderboard benchmarks/leaderboard/mixed --by fault_type
  fi
} > benchmarks/leaderboard/LEADERBOARD.md
cat benchmarks/leaderboard/LEADERBOARD.md
