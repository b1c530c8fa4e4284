#!/usr/bin/env bash
# Checks that `make test` compiled no dependency twice: from its log
# (cargo's "Compiling <crate> v<version>" lines), the crates outside the
# workspace compiled by the build step (the release binaries, as `make build`)
# must not be compiled again by the test step. A crate compiled again means
# its features differ between the two (a dev-dependency enabling one): list
# the feature in Cargo.toml's [workspace.dependencies] so one set serves both.
# Usage: make test 2>&1 | tee make-test.log; scripts/check-one-build.sh make-test.log
# Not yet in .ci/run: on a fresh clone it still finds tracing-subscriber, the
# regex crates, matchers, itertools 0.13 and fnv compiled twice (a
# dev-dependency's features; which one is not found yet).
set -euo pipefail
log=${1:?usage: $0 make-test.log}
phase() { # $1: 1 for the build step, 2 for the test step
  awk -v want="$1" '/^ *Finished /{n++} n+1==want && /^ *Compiling /{print $2" "$3}' "$log" |
    grep -Ev '^(rdb-|rdbd )' | sort -u
}
twice=$(comm -12 <(phase 1) <(phase 2))
built=$(phase 1 | wc -l)
tested=$(phase 2 | wc -l)
if [ -n "$twice" ]; then
  echo "check-one-build: compiled again by the test step (features differ):" >&2
  echo "$twice" >&2
  exit 1
fi
echo "check-one-build: $built dependencies compiled by the build step, $tested more (dev-only) by the test step, none twice"
