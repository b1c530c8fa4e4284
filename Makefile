# The commands README.md names. Everything goes through cargo; nothing else is
# needed on the machine but a Rust toolchain (see .ci/run for a fresh machine).

CARGO ?= cargo
OUT   ?= out

.PHONY: all build run paths test fuzz bench bench-deps log mon lint fmt clean

all: build

build:
	$(CARGO) build --release --workspace --locked

# The main job on the embedded defaults: rdbd plays 8mm_10dps (Max. CG Offset
# Length 8 mm at 10 °/s) on the simulated robot, rdb-log records the run into
# $(OUT)/runs/*.mcap, and rdbd prints the run report (also written as JSON).
run: build
	OUT=$(OUT) scripts/run-with-logger.sh --loopback --traj 8mm_10dps

# The paper's four joint paths as CSV and a Fig. 4-style plot.
paths:
	$(CARGO) run --release --locked -p rdb-traj-cli --bin rdb-traj -- gen --out-dir $(OUT)/paths --plot $(OUT)/fig4.png

# The end-to-end tests (tests/) run the workspace's binaries as separate
# processes, so build those first.
test:
	$(CARGO) build --workspace --bins --locked
	$(CARGO) test --workspace --locked

# Fuzzes rdb-protocol's decoder (drivers/protocol/fuzz, target `decode`) for
# FUZZ_SECONDS (default 300). Needs a nightly toolchain and cargo-fuzz
# (`cargo install cargo-fuzz --locked`). The corpus grows in
# drivers/protocol/fuzz/corpus/ from run to run; a crashing input is saved in
# fuzz/artifacts/decode/ and fails the target. No AddressSanitizer: the crate
# has no unsafe code and no dependencies, and without it the fuzzer runs
# more than twice as many inputs per second.
FUZZ_SECONDS ?= 300
fuzz:
	@command -v cargo-fuzz >/dev/null || { echo "make fuzz needs cargo-fuzz: cargo install cargo-fuzz --locked" >&2; exit 1; }
	cd drivers/protocol && $(CARGO) +nightly fuzz run --sanitizer none decode -- -max_total_time=$(FUZZ_SECONDS)

# Benchmarks report distributions and ratios against a reference measured in
# the same run (cyclictest for the loop): these VMs pause for 100+ ms.
# BENCH_SECONDS (default 60) sets each loop-latency measurement (in 5 s
# alternating rounds); BENCH_CHURN_ROUNDS (default 5) the reader-churn rounds.
bench: bench-deps
	$(CARGO) build --release --workspace --bins --locked
	$(CARGO) bench --locked -p rdb-model --bench pathgen
	$(CARGO) bench --locked -p rdbd --bench controller
	$(CARGO) bench --locked -p rdbd --bench loop_latency
	$(CARGO) bench --locked -p rdb-ipc --bench publish
	$(CARGO) bench --locked -p rdb-log --bench logging_rate
	$(CARGO) bench --locked -p rdb-sim --bench sim_speed
	$(CARGO) bench --locked -p rdb-e2e --bench reader_churn
	$(CARGO) bench --locked -p rdb-e2e --bench replay_speed

# Live tools for a run started elsewhere (e.g. `make run` in another terminal).
log:
	$(CARGO) run --release --locked -p rdb-log -- --out-dir $(OUT)/runs
mon:
	$(CARGO) run --release --locked -p rdb-mon

bench-deps:
	@command -v cyclictest >/dev/null && command -v stress-ng >/dev/null || \
	  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq rt-tests stress-ng; }

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets --locked -- -D warnings

fmt:
	$(CARGO) fmt --all

clean:
	$(CARGO) clean
	rm -rf $(OUT)
