#!/usr/bin/env bash
# Runs rdbd with rdb-log attached, as `make run` does: the logger records the
# run into one MCAP file, rdbd prints its run report. Arguments go to rdbd.
#   scripts/run-with-logger.sh --loopback --traj 8mm_10dps
set -euo pipefail
bin=${BIN:-${CARGO_TARGET_DIR:-target}/release}
out=${OUT:-out}/runs
mkdir -p "$out"

"$bin/rdb-log" --out-dir "$out" --once &
logger=$!
# rdb-log subscribes in well under a second; rdbd's events keep a history for
# late joiners, so this only avoids missing the first cycles.
sleep 1

set +e
"$bin/rdbd" --out-dir "$out" "$@"
status=$?
set -e

# The logger finishes its file on the run's end event; give it a moment, then
# ask it to finish (SIGINT finalises the file too).
for _ in $(seq 50); do kill -0 "$logger" 2>/dev/null || break; sleep 0.1; done
if kill -0 "$logger" 2>/dev/null; then kill -INT "$logger"; fi
wait "$logger" || true
exit "$status"
