#!/usr/bin/env bash
# Calibration sweep of the simulator (docs/simulator.md, "Calibration"): runs
# the paper's rolling grid as `rdbd experiment` runs it (same runs, seeds,
# measures and scorecard; `rdbd experiment sim-sweep` is a front end of the
# experiment crate) once per parameter set and prints one scorecard line
# each: the set, `rdbd experiment`'s one-line scorecard, the time, and
# `pinned ok/FAIL` (experiment/tests/paper_outcomes.rs's runs with these values).
#
#   scripts/sim-sweep.sh [-g] 'rolling.static_torque_nm=0.001 rolling.viscous_nm_s=0.002' '...'
#
# Each argument is one set: space-separated TABLE.KEY=VALUE overrides of
# drivers/sim/config/sim.toml. -g also runs the gaits (Table 5).
# SWEEP_ARGS adds `rdbd experiment sim-sweep` flags (--help lists them), e.g.
# SWEEP_ARGS="--seed 2".
set -euo pipefail
cd "$(dirname "$0")/.."
gaits=--no-gaits
if [[ "${1:-}" == "-g" ]]; then
    gaits=
    shift
fi
# `make build`'s build (the workspace's one feature set): after it, nothing
# is compiled.
cargo build --quiet --release --workspace --bins --locked
for set in "$@"; do
    args=()
    for kv in $set; do
        args+=(--set "$kv")
    done
    # shellcheck disable=SC2086 # gaits and SWEEP_ARGS split on purpose
    ./target/release/rdbd experiment sim-sweep --summary $gaits ${SWEEP_ARGS:-} "${args[@]}"
done
