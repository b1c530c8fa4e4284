#!/usr/bin/env bash
# Calibration sweep of the simulator (docs/simulator.md, "Calibration"): runs
# the paper's rolling grid on the real loop (daemon/examples/paper_grid.rs)
# once per parameter set and prints one scorecard line each.
#
#   scripts/sim-sweep.sh [-g] 'rolling.static_torque_nm=0.001 rolling.viscous_nm_s=0.002' '...'
#
# Each argument is one set: space-separated TABLE.KEY=VALUE overrides of
# drivers/sim/config/sim.toml. -g also runs the gaits (Table 5).
set -euo pipefail
cd "$(dirname "$0")/.."
gaits=--no-gaits
if [[ "${1:-}" == "-g" ]]; then
    gaits=
    shift
fi
cargo build --quiet --release -p rdbd --example paper_grid
for set in "$@"; do
    args=()
    for kv in $set; do
        args+=(--set "$kv")
    done
    ./target/release/examples/paper_grid --summary $gaits "${args[@]}"
done
