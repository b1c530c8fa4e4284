#!/usr/bin/env bash
# Calibration sweep of the simulator (docs/simulator.md, "Calibration"): runs
# the paper's rolling grid as `rdbd experiment` runs it (same runs, seeds,
# measures and scorecard; experiment/examples/paper_grid.rs is a front end of
# daemon::experiment) once per parameter set and prints one scorecard line
# each: the set, `rdbd experiment`'s one-line scorecard, the time, and
# `pinned ok/FAIL` (experiment/tests/paper_outcomes.rs's runs with these values).
#
#   scripts/sim-sweep.sh [-g] 'rolling.static_torque_nm=0.001 rolling.viscous_nm_s=0.002' '...'
#
# Each argument is one set: space-separated TABLE.KEY=VALUE overrides of
# drivers/sim/config/sim.toml. -g also runs the gaits (Table 5).
# PAPER_GRID_ARGS adds paper_grid flags, e.g. PAPER_GRID_ARGS="--seed 2".
set -euo pipefail
cd "$(dirname "$0")/.."
gaits=--no-gaits
if [[ "${1:-}" == "-g" ]]; then
    gaits=
    shift
fi
cargo build --quiet --release -p rdb-experiment --example paper_grid
for set in "$@"; do
    args=()
    for kv in $set; do
        args+=(--set "$kv")
    done
    # shellcheck disable=SC2086 # gaits and PAPER_GRID_ARGS split on purpose
    ./target/release/examples/paper_grid --summary $gaits ${PAPER_GRID_ARGS:-} "${args[@]}"
done
