# The commands README.md names. Everything goes through cargo; nothing else is
# needed on the machine but a Rust toolchain (see .ci/run for a fresh machine).

CARGO ?= cargo
OUT   ?= out

.PHONY: all build run test bench bench-deps lint fmt clean

all: build

build:
	$(CARGO) build --release --workspace --locked

# The main job on the embedded defaults. Until rdbd exists (issue 4) this
# generates the paper's four joint paths (2, 4, 6, 8 mm at 0.1°), prints their
# summaries, writes them as CSV under $(OUT)/paths and plots them like Fig. 4.
run:
	$(CARGO) run --release --locked -p rdb-traj --bin rdb-traj -- gen --out-dir $(OUT)/paths --plot $(OUT)/fig4.png

# The end-to-end tests (tests/) run the workspace's binaries as separate
# processes, so build those first.
test:
	$(CARGO) build --workspace --bins --locked
	$(CARGO) test --workspace --locked

# Benchmarks report distributions and ratios against a reference measured in
# the same run (cyclictest for the loop): these VMs pause for 100+ ms.
# BENCH_SECONDS (default 60) sets each loop-latency measurement.
bench: bench-deps
	$(CARGO) bench --locked -p rdb-model --bench pathgen
	$(CARGO) bench --locked -p rdbd --bench controller
	$(CARGO) bench --locked -p rdbd --bench loop_latency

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
