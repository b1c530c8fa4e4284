# The commands README.md names. Everything goes through cargo; nothing else is
# needed on the machine but a Rust toolchain (see .ci/run for a fresh machine).

CARGO ?= cargo
OUT   ?= out

.PHONY: all build run test bench lint fmt paths clean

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

bench:
	$(CARGO) bench --locked -p rdb-model --bench pathgen

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets --locked -- -D warnings

fmt:
	$(CARGO) fmt --all

clean:
	$(CARGO) clean
	rm -rf $(OUT)
