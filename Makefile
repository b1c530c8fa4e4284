# The commands README.md names. Everything goes through cargo; nothing else is
# needed on the machine but a Rust toolchain (see .ci/run for a fresh machine).

CARGO ?= cargo
OUT   ?= out
# The programs `make build` builds. The targets below run them from here
# instead of `cargo run -p`, which resolves features for one package and so
# compiles part of the dependency tree again.
BIN   := target/release

.PHONY: all build run run-packages paths experiments test firmware fuzz fuzz-faults bench bench-deps soak log mon lint fmt clean

all: build

build:
	$(CARGO) build --release --workspace --bins --locked

# The main job on the embedded defaults: rdbd plays 8mm_10dps (Max. CG Offset
# Length 8 mm at 10 °/s) on the simulated robot, rdb-log records the run into
# $(OUT)/runs/*.mcap, and rdbd prints the run report (also written as JSON).
# No seed: rdbd's default simulator seed 1, the run a user gets from
# `rdbd --traj 8mm_10dps` (it rolls 359.8°; 7 of simulator seeds 1-8 roll,
# 86 of 100 runs at held-out base seeds 3-22; the paper's robot 5 of 5;
# docs/simulator.md, step 16).
# It builds only the two programs it runs (about 60 % of make build's
# compile work: 3 min 51 s on a fresh clone here), with make build's features (crate rdb-workspace-hack), so a
# make build or make test after it compiles no dependency again
# (scripts/check-one-build.sh checks it).
RUN_PACKAGES := -p rdbd -p rdb-log
run:
	$(CARGO) build --release --locked $(RUN_PACKAGES)
	OUT=$(OUT) scripts/run-with-logger.sh --loopback --traj 8mm_10dps

run-packages:
	@echo $(RUN_PACKAGES)

# The paper's four joint paths as CSV and a Fig. 4-style plot.
paths: build
	$(BIN)/rdb-traj gen --out-dir $(OUT)/paths --plot $(OUT)/fig4.png

# The paper's experiments on the simulated robot: `rdbd experiment --grid
# paper` runs the rolling grid (2, 4, 6, 8 mm x 10, 20, 30 °/s, five runs each)
# and the flipping and inchworm gaits (ten runs each) in batch, writes Tables
# 2-5 beside the paper's values, every run's report and an index into
# $(OUT)/experiments and prints the scorecard; rdb-traj then draws Figs. 4 and
# 6 and Table 5's energy (README.md, "Reproducing the paper's tables").
# EXPERIMENT_ARGS adds flags, e.g. EXPERIMENT_ARGS="--runs 2 --seed 7".
EXPERIMENT_ARGS ?=
experiments: build
	$(BIN)/rdbd experiment --grid paper --out $(OUT)/experiments --no-plots $(EXPERIMENT_ARGS)
	$(BIN)/rdb-traj plot-experiments $(OUT)/experiments

# The end-to-end tests (tests/) run the workspace's binaries as separate
# processes, so build those first. In the release profile, as `make build`:
# the dependency tree is compiled once for every target here (one feature
# set: Cargo.toml's workspace dependencies list every feature a member uses),
# and the simulator-heavy tests run optimised.
# The firmware images first (quietly: check-one-build.sh reads this log's
# Compiling/Finished lines as the two steps below): tests/tests/firmware_qemu.rs
# runs the emulator's in qemu.
test:
	@$(MAKE) --no-print-directory firmware FIRMWARE_FLAGS=--quiet
	$(CARGO) build --release --workspace --bins --locked
	$(CARGO) test --release --workspace --locked

# The I/O board's firmware (docs/firmware.md): firmware/board, its own
# workspace and lockfile, for thumbv7em-none-eabihf. Builds the real board's
# images (blackpill: WeAct Black Pill, STM32F411CE, host on USB;
# blackpill-uart: the same on USART1) and the emulator's
# (emulator: qemu netduinoplus2, for the tests), and prints each one's flash
# and static RAM use (the stack has the rest of the 128 KiB).
FIRMWARE_DIR := firmware/board
FIRMWARE_OUT := $(FIRMWARE_DIR)/target/thumbv7em-none-eabihf/release
FIRMWARE_FLAGS ?=
firmware:
	@rustup target list --installed 2>/dev/null | grep -qx thumbv7em-none-eabihf || \
	  { echo "make firmware needs the target: rustup target add thumbv7em-none-eabihf" >&2; exit 1; }
	cd $(FIRMWARE_DIR) && $(CARGO) build --release --bins --locked $(FIRMWARE_FLAGS)
	@for image in blackpill blackpill-uart emulator; do \
	  sizes=$$(size $(FIRMWARE_OUT)/$$image) || exit 1; \
	  echo "$$sizes" | awk -v image=$$image 'NR == 2 { \
	    printf "firmware %-14s flash %6d B (text %d + data %d), static RAM %6d B (data %d + bss %d): %s\n", \
	      image, $$1 + $$2, $$1, $$2, $$2 + $$3, $$2, $$3, "$(FIRMWARE_OUT)/" image }' || exit 1; \
	done

# Fuzzes for FUZZ_SECONDS in all (default 300): half on rdb-protocol's
# decoder (drivers/protocol/fuzz, target `decode`), a quarter each on
# rdb-log's run-file reader and its recovery of a `.part` (logger/fuzz,
# targets `read_run` and `recover`, seeded with the small real recordings in
# logger/fuzz/seeds/). Needs a nightly toolchain and cargo-fuzz (`cargo
# install cargo-fuzz --locked`). Each corpus grows in its fuzz/corpus/ from
# run to run; a crashing input is saved in fuzz/artifacts/<target>/ and fails
# the target. rdb-log's targets run under a memory bound: any input that
# makes the reader hold more than FUZZ_RSS_MB (default 512 MiB, far above
# the 16 MiB a record may take) fails, as does a single allocation above 64
# MiB where the sanitizer's malloc hooks exist. No AddressSanitizer: the
# crates have no unsafe code of their own, and without it the fuzzer runs
# more than twice as many inputs per second.
FUZZ_SECONDS ?= 300
FUZZ_RSS_MB ?= 512
FUZZ_LOG_SECONDS = $(shell expr $(FUZZ_SECONDS) / 4 + 1)
FUZZ_LIMITS = -rss_limit_mb=$(FUZZ_RSS_MB) -malloc_limit_mb=64
fuzz:
	@command -v cargo-fuzz >/dev/null || { echo "make fuzz needs cargo-fuzz: cargo install cargo-fuzz --locked" >&2; exit 1; }
	cd drivers/protocol && $(CARGO) +nightly fuzz run --sanitizer none decode -- -max_total_time=$(shell expr $(FUZZ_SECONDS) / 2 + 1)
	cd logger && mkdir -p fuzz/corpus/read_run fuzz/corpus/recover && \
	  $(CARGO) +nightly fuzz run --sanitizer none read_run fuzz/corpus/read_run fuzz/seeds -- -max_total_time=$(FUZZ_LOG_SECONDS) $(FUZZ_LIMITS) && \
	  $(CARGO) +nightly fuzz run --sanitizer none recover fuzz/corpus/recover fuzz/seeds -- -max_total_time=$(FUZZ_LOG_SECONDS) $(FUZZ_LIMITS)

# Fault schedules (issue 22): proptest schedules of overlapping faults
# through the real loop and controller over the simulated board on the
# simulated clock (daemon/tests/fault_schedules.rs; `make test` runs 500),
# for FAULT_SECONDS (default 120, about 13 000 schedules on an idle 2-core
# machine), or FAULT_CASES of them when that is given (make fuzz-faults
# FAULT_CASES=10000); prints how many ran and how long they took. A
# failing schedule is shrunk, printed, and saved in
# daemon/proptest-regressions/fault_schedules.txt, which every later run
# (make test too) replays first. --workspace, not -p rdb-daemon: the same
# features as make test, so after it nothing but the test is compiled.
FAULT_SECONDS ?= 120
fuzz-faults:
	$(if $(FAULT_CASES),FAULT_CASES=$(FAULT_CASES),FAULT_SECONDS=$(FAULT_SECONDS)) $(CARGO) test --release --locked --workspace --test fault_schedules -- --nocapture fault_schedules_keep_the_invariants

# Benchmarks report distributions and ratios against a reference measured in
# the same run (cyclictest for the loop): these VMs pause for 100+ ms.
# BENCH_SECONDS (default 60) sets each loop-latency measurement (in 5 s
# alternating rounds); BENCH_CHURN_ROUNDS (default 5) the reader-churn rounds.
# fit_time's paper fit has a small budget; FIT_BENCH_EVALUATIONS=50
# FIT_BENCH_PARAMS=default FIT_BENCH_TRAIN_SEEDS=1,2 FIT_BENCH_TEST_SEEDS=3-7
# times the full `rdbd fit --paper` (fit/benches/fit_time.rs).
bench: bench-deps
	$(CARGO) build --release --workspace --bins --locked
	$(CARGO) bench --locked -p rdb-model --bench pathgen
	$(CARGO) bench --locked -p rdb-daemon --bench controller
	$(CARGO) bench --locked -p rdb-daemon --bench loop_latency
	$(CARGO) bench --locked -p rdb-ipc --bench publish
	$(CARGO) bench --locked -p rdb-log --bench logging_rate
	$(CARGO) bench --locked -p rdb-sim --bench sim_speed
	$(CARGO) bench --locked -p rdb-e2e --bench reader_churn
	$(CARGO) bench --locked -p rdb-e2e --bench replay_speed
	$(CARGO) bench --locked -p rdb-fit --bench fit_time

# The soak (not in `make test`): rdbd against `rdb-sim --pty` for SOAK_MINUTES
# (default 10) with every fault kind in turn and mixed, rdb-log and rdb-mon
# killed at random, rdbd killed -9 and restarted; prints a table per fault kind
# and fails if a run ends other than its fault should end it, PWM is not zero
# within 3 cycles of a link fault, or a recording does not read back
# (docs/operating.md, "Soak"). SOAK_SEED=N replays a plan, SOAK_KEEP=1 keeps
# its directory.
SOAK_MINUTES ?= 10
soak: build
	SOAK_MINUTES=$(SOAK_MINUTES) $(CARGO) bench --locked -p rdb-e2e --bench soak

# Live tools for a run started elsewhere (e.g. `make run` in another terminal).
log: build
	$(BIN)/rdb-log --out-dir $(OUT)/runs
mon: build
	$(BIN)/rdb-mon

bench-deps:
	@command -v cyclictest >/dev/null && command -v stress-ng >/dev/null || \
	  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq rt-tests stress-ng; }

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets --locked -- -D warnings
	cd $(FIRMWARE_DIR) && $(CARGO) fmt -- --check && $(CARGO) clippy --release --locked -- -D warnings

fmt:
	$(CARGO) fmt --all
	cd $(FIRMWARE_DIR) && $(CARGO) fmt

clean:
	$(CARGO) clean
	rm -rf $(OUT)
